"""Tests of petal.apps."""
