"""Errors and warnings of the analysis part.

:class:`InputError` derives from :class:`selfprop.errors.SceneError`, so the ``selfprop``
command line prints it as one line ``selfprop: error: ...`` and exits with status 2;
library callers can catch it as a ``ValueError``.
"""

from __future__ import annotations

from selfprop.errors import SceneError


class InputError(SceneError):
    """An input file that cannot be analysed: the message names the file, what is wrong and the fix."""


class TruncatedDumpWarning(UserWarning):
    """A dump's last frame was cut off mid-write; the frames before it were read.

    Filter it like any warning, e.g.
    ``warnings.simplefilter("ignore", TruncatedDumpWarning)``.
    """
