"""The ``cpgjax`` command: ``main`` parses and dispatches; ``train`` holds train and judge."""
from .main import main

__all__ = ["main"]
