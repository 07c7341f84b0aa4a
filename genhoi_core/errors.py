"""Exception hierarchy shared by every genhoi_core module.

All user-facing validation errors derive from :class:`GenHOIError` (itself a
``ValueError``) so that callers such as the ROS nodes can catch one type, reject
the request with ``str(err)`` as the reason, and keep serving.
"""


class GenHOIError(ValueError):
    """Base class of every error caused by bad input to genhoi."""


class SequenceError(GenHOIError):
    """An HOI sequence has the wrong shape, non-finite values or a bad fps."""


class SkeletonError(GenHOIError):
    """An unknown joint name or a wrong joint count."""


class MeshError(GenHOIError):
    """An object mesh is unusable (empty, non-finite, degenerate, too big...)."""


class EmptyMeshError(MeshError):
    """The mesh has no vertices or no faces."""


class NonFiniteMeshError(MeshError):
    """The mesh has NaN or inf vertex coordinates."""


class DegenerateMeshError(MeshError):
    """The mesh has no non-degenerate faces, or all vertices coincide."""


class MeshTooLargeError(MeshError):
    """The mesh has more faces (or bytes) than the configured limit."""


class MeshScaleError(MeshError):
    """The mesh extent is outside the plausible range for a handheld object."""


class FileFormatError(GenHOIError):
    """A file is truncated, of the wrong format version, or not a file."""


class WeightsError(GenHOIError):
    """A checkpoint is missing, not safetensors, or does not match its config."""


class OutputError(GenHOIError):
    """An output path is empty, a link, not writable, or a folder that would be overwritten."""


class IntegrityError(WeightsError):
    """A shipped weight file does not match its sha256 in the manifest."""


class ConfigError(GenHOIError):
    """A model or run configuration has an unknown field, a wrong type or a value out of range."""


class DeviceError(GenHOIError):
    """A torch device name that is malformed or not present on this machine."""
