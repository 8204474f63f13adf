"""FMUs of the project: each model keeps its pure numerics apart from its FMI glue."""

__version__ = "0.1.0"
