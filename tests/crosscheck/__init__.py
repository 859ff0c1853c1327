"""Tests of petal.crosscheck."""
