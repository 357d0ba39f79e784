"""Tests of topotorch.pipeline."""
