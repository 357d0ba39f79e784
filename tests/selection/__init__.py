"""Tests of topotorch.selection."""
