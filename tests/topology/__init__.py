"""Tests of topotorch.topology."""
