"""Scenario model, datasets, goal paths, sample building and the DataModule."""
