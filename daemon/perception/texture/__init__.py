"""Texture and colour features: LBP, MR8 + textons, HOG, hue histograms, patch sampling."""
