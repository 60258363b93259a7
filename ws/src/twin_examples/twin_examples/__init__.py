"""Templates to copy: your own controller against the twin (README.md)."""
