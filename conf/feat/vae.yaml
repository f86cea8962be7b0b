# feat=vae: VAE features. phi is the posterior mean; trained by the negative ELBO.
# feat.spherical=true (the default) is the reference's 'vaesph' (one learned pixel scale); false is 'vaenonsph'.
kind: vae
