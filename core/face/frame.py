"""The canonical face frame from its defining pieces (Wang et al. 2006, section 3.1, "Aligning Model").

Right-handed, millimetres: origin at the nose tip; +x along the symmetry plane's normal, pointing
to the subject's left; +y from the nose tip toward the nose base (toward the forehead); +z = x
cross y, out of the face. Then the face is turned by ``tilt_deg`` (default 20, the paper's) about
+x, forehead away from the viewer (+y toward -z). The line from the tip to the root of the nose
leans forward by about 30 degrees in an upright face; the paper turns the model by 20 degrees so
the face stands nearly upright and its depth projects onto the x-y plane without folding. The
paper writes "counterclockwise" without fixing the viewpoint; this sign serves that purpose.
"""

from __future__ import annotations

import numpy as np

from ..errors import NotAFace
from ..geometry import rigid

DEFAULT_TILT_DEG = 20.0


def canonical_frame(nose_tip, nose_base, normal, outward, tilt_deg: float = DEFAULT_TILT_DEG):
    """``(R, t)`` mapping input points to the canonical frame (``c = x @ R.T + t``).

    ``normal``: the symmetry plane's normal (either sign); ``outward``: any vector pointing out of
    the face, which fixes the signs of x and z (z must point out, x follows from x = y cross z).
    """
    x = np.asarray(normal, dtype=np.float64)
    x = x / np.linalg.norm(x)
    y = np.asarray(nose_base, dtype=np.float64) - np.asarray(nose_tip, dtype=np.float64)
    y = y - (y @ x) * x
    if np.linalg.norm(y) < 1e-9:
        raise NotAFace("could not find a face: the nose base lies on the symmetry normal through the nose tip")
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    if z @ np.asarray(outward, dtype=np.float64) < 0:
        x, z = -x, -z
    r = rigid.rotation_about_axis((1.0, 0.0, 0.0), -float(tilt_deg)) @ np.stack([x, y, z])
    return r, -r @ np.asarray(nose_tip, dtype=np.float64)
