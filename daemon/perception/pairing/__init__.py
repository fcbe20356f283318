"""Pairing signatures, matching (greedy and certified optimal), strays."""
