"""Tests of topotorch.evaluation."""
