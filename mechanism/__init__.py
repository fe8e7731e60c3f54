"""cableloop package."""
