"""Tests of topotorch.data."""
