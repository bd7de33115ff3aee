"""Baseline strategy plug-ins (registered through the `codesign.strategies` entry point)."""
