"""Offline training: data sets, splits and model fitting (never on the daemon's hot path)."""
