"""One exception hierarchy for the whole project.

Library code raises these; only the CLI (``splatr_pipeline.cli``) turns them into one-line
messages and exit codes. Every error that concerns a file names it.
"""

from __future__ import annotations

from pathlib import Path


class SplatrError(Exception):
    """Base of every error splatr raises on purpose (an expected failure, not a bug)."""

    exit_code = 2

    def __init__(self, message: str, path: str | Path | None = None):
        self.path = Path(path) if path is not None else None
        self.message = message
        super().__init__(f"{self.path}: {message}" if self.path is not None else message)


# --- data and formats -------------------------------------------------------------------------


class DataError(SplatrError):
    """A file or folder of a dataset is missing, unreadable or not what it should be."""


class NotFoundError(DataError):
    """An expected file, episode, stage output or key does not exist."""


class CorruptFileError(DataError):
    """A file is truncated, damaged or not of the expected kind (a foreign file)."""


class FormatVersionError(DataError):
    """A file was written by a newer (or unknown) format version than this splatr reads."""


class SchemaMismatchError(DataError):
    """A table or array does not have the declared schema (columns, types, shapes)."""


class IncompleteRecordingError(DataError):
    """A recording was not closed (its writer died); ``recover_recording`` can finalize it."""


class OverwriteError(DataError):
    """Writing would replace existing data and no explicit overwrite flag was given."""


class IntegrityError(DataError):
    """A file's content hash or size differs from the one in the manifest."""


# --- configuration and input ----------------------------------------------------------------


class ConfigError(SplatrError):
    """A setting, option value or recipe is invalid."""


class UnknownEpisodeError(ConfigError):
    """An episode id does not parse or names a room/split/index that does not exist."""


# --- worlds and simulators -----------------------------------------------------------------


class WorldError(SplatrError):
    """A world (simulator backend) cannot be started or used."""


class AssetsMissingError(WorldError):
    """A package of assets the world needs is not installed (the message gives the install command)."""


class RenderBackendError(WorldError):
    """No usable headless GL backend (the message names the Debian packages to install)."""


class SimulatorUnavailableError(WorldError):
    """The simulator binary or build is not available on this machine (e.g. no AI2-THOR build)."""


# --- models and devices --------------------------------------------------------------------


class ModelWeightsError(SplatrError):
    """Model weights are missing, random (test-only) where real ones are required, or unreadable."""


class DeviceError(SplatrError):
    """The requested compute device or native backend (CUDA, gsplat) is not available."""
