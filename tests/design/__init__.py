"""Tests of petal.design (the sections of a design file)."""
