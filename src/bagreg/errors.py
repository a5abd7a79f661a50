"""The errors bagreg raises for problems a user can fix (bad files, bad settings, no data).

The CLI and the service turn ``BagregError`` into one line for the user (exit code 2, or a
4xx JSON body); anything else is a bug and is reported as one.
"""


class BagregError(Exception):
    """A problem with what the user gave: the message says what was wrong and what to do."""


class PointCloudFileError(BagregError):
    """A point cloud, mesh or depth file that cannot be read; the message names the file."""

    def __init__(self, path: object, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


class DataNotFoundError(BagregError):
    """A data set (for example ModelNet40) is not where bagreg looked."""


class ConfigError(BagregError):
    """A configuration value that is unknown or impossible."""
