"""Tests of petal.native."""
