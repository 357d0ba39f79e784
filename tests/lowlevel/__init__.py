"""Tests of topotorch.lowlevel."""
