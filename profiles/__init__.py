"""Bundled printer/material profiles (TOML), shipped as package data."""
