# feat=rf: random features. A randomly initialised CNN, frozen for the whole run.
kind: rf
dim: 512
layernorm: false
batchnorm: false
