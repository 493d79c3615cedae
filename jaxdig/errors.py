"""User-facing errors.

:class:`JaxdigError` is an error the user can act on (a bad argument, a
missing or incompatible file); the command line prints its message as one
line, without a traceback. Scene validation raises
:class:`jaxdig.scene.SceneError` instead.
"""

__all__ = ["JaxdigError"]


class JaxdigError(Exception):
    """An error caused by the user's input, reported as one line."""
