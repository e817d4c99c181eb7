"""Exception and warning types of the toolkit.

User-facing errors subclass built-in exceptions so callers can catch ``ValueError`` or
``RuntimeError``; the CLI turns any :class:`ReproError` into a one-line message and exit status 2.
Messages say what was expected, what arrived, and where (file, line or key path).
"""


class ReproError(Exception):
    """Base class of every error the toolkit raises on purpose."""


class ConfigError(ReproError, ValueError):
    """A configuration file or value is invalid (names the file, the key path and what was expected)."""


class GraphError(ReproError, ValueError):
    """A communication graph is malformed (bad ids, self-loops, no spanning tree where one is required)."""


class ShapeError(ReproError, ValueError):
    """An array has the wrong shape for the documented convention."""


class DataFormatError(ReproError, ValueError):
    """A data file (motion-capture CSV, saved run) does not follow the expected layout."""


class SolverFailure(ReproError, RuntimeError):
    """A QP or NLP solve failed and the configured policy is to raise."""


class PlantDiverged(ReproError, RuntimeError):
    """The plant returned an unusable state before any control step could be recorded."""


class ReproWarning(UserWarning):
    """A warning issued by the toolkit; the test suite escalates it to an error."""
