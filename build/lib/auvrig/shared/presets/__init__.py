"""Shipped model presets (TOML), usable by name wherever a MODEL is taken."""
