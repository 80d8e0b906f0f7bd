"""The exceptions the renderer raises on purpose. Each names the setting or file and the fix."""

__all__ = ["SyntheticConfigError", "SyntheticError", "SyntheticFileError"]


class SyntheticError(Exception):
    """Base class of every error the renderer raises on purpose."""


class SyntheticConfigError(SyntheticError, ValueError):
    """A renderer setting or argument is invalid (names it and the fix)."""


class SyntheticFileError(SyntheticError, ValueError):
    """A file or folder the renderer reads or writes is missing, unreadable or malformed
    (an output folder, a texture photo, or a rendered sequence's depth, poses or camera)."""
