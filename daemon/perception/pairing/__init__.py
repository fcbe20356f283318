"""Pairing socks: signatures (``signature``, design cues in ``design``), the certified matching
solver with strays (``matching``), learning the model (``learn``) and its file (``modelfile``).
Import the modules by their full path; this package re-exports nothing."""
