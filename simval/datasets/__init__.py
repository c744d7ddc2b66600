"""Scenario suites and dataset generation (``simval generate``): templates, seeded draws, parallel writing."""
