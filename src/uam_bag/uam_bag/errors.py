"""Errors of the flight-bag tools."""

from pathlib import Path
from typing import Union


class BagError(ValueError):
    """A bag cannot be opened, read, written or repaired; the message names the file and why."""

    def __init__(self, path: Union[str, Path], problem: str) -> None:
        self.path = str(path)
        self.problem = problem
        super().__init__(f'{self.path}: {problem}')
