"""The exception tree of kitti-prep.

Every error raised on purpose derives from :class:`KittiPrepError` and from the builtin that
describes it best, so callers can catch either. The CLI prints ``str(error)`` as one line and
exits with status 2.
"""


class KittiPrepError(Exception):
    """Root of every error that kitti-prep raises on purpose."""


class DataLayoutError(KittiPrepError, FileNotFoundError):
    """A file or folder that the split needs is missing or misplaced."""


class CorruptFileError(KittiPrepError, ValueError):
    """A file exists but cannot be decoded (truncated PNG, wrong bit depth, bad numbers)."""


class CalibrationError(KittiPrepError, ValueError):
    """A calibration file lacks a needed key or holds values that make no sense."""


class ShapeError(KittiPrepError, ValueError):
    """An array has the wrong shape or size (e.g. frames of different sizes in one sequence)."""


class ConfigError(KittiPrepError, ValueError):
    """A pipeline configuration or a command-line option is invalid."""


class ShardError(KittiPrepError, OSError):
    """A shard or manifest is missing, corrupt, truncated or of an unknown schema."""


class OutputLockedError(KittiPrepError, FileExistsError):
    """Another build holds the output folder."""


class MaskError(KittiPrepError, ValueError):
    """Instance masks that cannot be used (unknown image, wrong size, malformed RLE)."""


class CheckpointError(KittiPrepError, OSError):
    """A training checkpoint is missing, unreadable or does not fit the requested run."""


class TaskError(KittiPrepError, RuntimeError):
    """A build task kept failing (a crashed worker, say) after all its retries."""


TORCH_INSTALL_HINT = "pip install 'kitti-prep[train]'"
"""How to get torch (and torchvision), the trainer's and the segmenter's extra dependency."""


class TorchMissingError(KittiPrepError, ModuleNotFoundError):
    """torch is not installed and a feature needs it (``name`` is ``"torch"``); the message ends
    with :data:`TORCH_INSTALL_HINT`."""
