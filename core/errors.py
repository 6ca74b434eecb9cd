"""The errors core raises that a caller may want to tell apart, all under ``FaceReconError``, a
``ValueError`` (so ``except ValueError`` keeps catching everything bad input causes).

Other bad arguments (a negative radius, an unknown method name) stay plain ``ValueError``s: a
caller fixes those, it does not branch on them.
"""


class FaceReconError(ValueError):
    """Bad input core cannot work with; the message says what is wrong."""


class BadMesh(FaceReconError):
    """A mesh or point array that cannot be used: wrong shape, NaN or infinite coordinates, bad or
    missing triangles, too few points."""


class BadImage(FaceReconError):
    """An image file or array that cannot be read or used (missing, empty, undecodable, wrong
    shape or type, too small)."""


class NotAFace(FaceReconError):
    """The surface holds no face the alignment can find (messages start "could not find a face")."""


class NoFaceFound(NotAFace):
    """The detector found no frontal face in the photo."""


class NoOverlap(FaceReconError):
    """Two things that must overlap do not: a mesh and the crop cylinder, a scan and its reference,
    a face prior and the photo crop."""
