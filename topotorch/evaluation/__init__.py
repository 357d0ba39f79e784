"""Evaluation: trajectory and signature metrics, the horizon driver, paired statistics, CV."""
