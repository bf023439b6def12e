"""plugnav's exceptions. The CLI turns any ``PlugnavError`` into a one-line message and exit status 2."""

from __future__ import annotations


class PlugnavError(Exception):
    """Base of every error plugnav raises on purpose; its message is meant for the user."""


class ConfigError(PlugnavError):
    """A configuration file, preset or ``--set`` override is invalid."""


class EpisodeFormatError(PlugnavError):
    """An episode file does not follow the R2R VLN-CE format."""


class MissingDependency(PlugnavError):
    """An optional dependency (an extra, a system package) is not installed."""


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived (what SLURM and Kubernetes send): stopped like Ctrl-C, the record being written kept."""


class RunAborted(PlugnavError):
    """A run stopped itself: too many episodes in a row ended in an error (a server down, wrong episodes)."""


class ServerLimitError(ConfigError):
    """A server refused a request for a limit it was started with (images per prompt, context length).

    No episode can pass it, so the evaluation driver lets it stop the run instead of recording it per episode.
    """
