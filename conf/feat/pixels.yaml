# feat=pixels: the normalised pixels themselves, predicted by an action-conditioned U-Net.
kind: pixels
