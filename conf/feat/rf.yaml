# feat=rf: random features. A randomly initialised CNN, frozen for the whole run.
kind: rf
