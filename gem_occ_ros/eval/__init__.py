"""Evaluation: surface ground truth under the target construction's visibility masks, and map scores."""
