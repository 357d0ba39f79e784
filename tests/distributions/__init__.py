"""Tests of topotorch.distributions."""
