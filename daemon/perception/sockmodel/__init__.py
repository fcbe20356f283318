"""The parametrised sock models and their fit by coordinate descent (landmarks)."""
