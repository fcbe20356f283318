"""Segmentation of socks from the background into one region per sock."""
