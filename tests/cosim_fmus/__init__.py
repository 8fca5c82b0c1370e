"""Small generic pythonfmu FMUs for the co-simulation master tests (see build.py)."""
