"""concordctl: continual human-AI coordination research toolkit (Concord)."""

__version__ = "0.1.0"
