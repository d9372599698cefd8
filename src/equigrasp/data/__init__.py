"""Grasp data: synthesis, importers, datasets."""
