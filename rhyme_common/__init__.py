"""Helpers every package shares, and nothing heavy: atomic writes (``atomic``), the config
base class and its presets (``configs``), the command-line usage error (``cli``)."""
