"""Tests of petal.codegen."""
