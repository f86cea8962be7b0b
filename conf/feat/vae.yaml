# feat=vae: VAE features. phi is the posterior mean; trained by the negative ELBO.
# spherical=true is the reference's 'vaesph' (one learned pixel scale); false is 'vaenonsph'.
kind: vae
dim: 512
batchnorm: false
spherical: true
