"""Tests of topotorch.highlevel."""
