"""One exception type per kind of user error; each message names the file or field and the fix.

They live in `nav` because it is the package every other one may import; the CLI catches
`TnrError` and prints its message without a traceback.
"""


class TnrError(Exception):
    """Base of every error a user can cause (bad file, wrong name, shape mismatch)."""


class ConfigError(TnrError):
    """A configuration field has a wrong name, type or value."""


class SceneError(TnrError):
    """An unknown scene or variant, or a scene that does not compile."""


class TeachMapError(TnrError):
    """A teach map is missing, corrupt, or was made with another extractor or camera."""


class WeightsError(TnrError):
    """A weight file is missing, corrupt, or does not fit the network."""


class RenderError(TnrError):
    """Offscreen rendering cannot start (no GL) or the camera exceeds the offscreen buffer."""


class SequenceError(TnrError):
    """A recorded sequence file is missing, corrupt, of another format version, or has a dropped or
    repeated frame."""
