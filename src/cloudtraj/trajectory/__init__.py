"""trajectory layer."""
