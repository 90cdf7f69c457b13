"""Thin click commands over the ground library; one module per command."""
