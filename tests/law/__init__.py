"""Tests of petal.law."""
