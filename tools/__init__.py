"""Development helpers for pbgi: wheel pins, pytest plugin. Never shipped in the extension zip."""
