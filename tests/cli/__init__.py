"""Tests of topotorch.cli."""
