"""Exporters: write pipeline outputs in the layouts other projects' loaders read."""
