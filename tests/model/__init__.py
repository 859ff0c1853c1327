"""Tests of petal.model."""
