"""Segmentation of socks from the background into one region per sock: stages as functions
(scene and background model, foreground, split, refine, flags) and the image scale of
uncalibrated frames (:mod:`.scale`)."""
