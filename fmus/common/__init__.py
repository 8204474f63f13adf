"""Pieces shared by the FMUs: validation errors and the pythonfmu glue base class."""
