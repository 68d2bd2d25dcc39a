"""Exceptions of the core: a configuration the package refuses, each kind its own type."""


class ConfigurationError(ValueError):
    """
    A run's configuration is refused; the message starts with the offending setting.

    A node logs it as one FATAL line and exits with status 2; the command line prints it
    and exits with status 2.
    """


class ScenarioError(ConfigurationError):
    """
    A scenario (file, override or plant definition) is invalid.

    The message starts with the offending key, e.g. ``links.failure_rate: must be > 0``.
    """


class EnvironmentVariableError(ConfigurationError):
    """
    An environment variable the package reads holds a value it does not know.

    The message starts with the variable's name, e.g. ``MAS_SYNC_EXECUTOR: 'x' is not ...``.
    """


class RunDirectoryError(ConfigurationError):
    """
    A run directory cannot take this run (it holds the output of another one).

    The message starts with ``run_dir:``.
    """


class RunDataError(ConfigurationError):
    """
    A file of a run directory is damaged, or is not what a run writes.

    The message starts with the file's path, e.g. ``run/trace.csv: line 7: agent id -5 ...``.
    """
