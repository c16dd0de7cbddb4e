"""One exception hierarchy for everything a user can get wrong.

Every error names *where* (a file, topic, view, field), *what* was wrong and *how to fix it*,
so that the CLI can print it as a single line and a node can log it and exit.
"""

from __future__ import annotations


class ViewselError(Exception):
    """Base class of every error viewsel_ros raises on purpose.

    Args:
        where: the file, topic, view or field the problem is in (may be empty).
        problem: what is wrong, in one sentence.
        fix: what the user should do about it (may be empty).
    """

    def __init__(self, where: str, problem: str, fix: str = "") -> None:
        self.where = str(where)
        self.problem = str(problem)
        self.fix = str(fix)
        super().__init__(self.one_line())

    def one_line(self) -> str:
        """The error as one line: ``where: problem (fix: ...)``."""
        text = f"{self.where}: {self.problem}" if self.where else self.problem
        if self.fix:
            text += f" (fix: {self.fix})"
        return text


class ConfigError(ViewselError):
    """A views file, parameter file, label CSV or command-line value is invalid."""


class ContractError(ViewselError):
    """Recorded data does not follow the recording contract (topics, trials, labels)."""


class BagError(ViewselError):
    """A bag cannot be opened or read (missing, empty, truncated, corrupt, unsupported)."""


class ImageError(ViewselError):
    """An image message cannot be decoded (unknown encoding, bad size, corrupt data)."""


class BackboneError(ViewselError):
    """The CNN backbone file is missing, has the wrong checksum, or fails to run."""


class BundleError(ViewselError):
    """A model bundle is missing, incomplete, tampered with, or does not match this code."""


class DataError(ViewselError):
    """The data set cannot support what was asked (too few trials or classes, folds, ...)."""
