"""Typed, validated configuration (TOML -> frozen dataclasses)."""
