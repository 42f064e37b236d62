"""Tests of the device drivers against their emulators."""
