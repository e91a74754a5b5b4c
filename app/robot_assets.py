"""Loading a URDF with its visual meshes for the viewer.

The example-robot-data wheel's ``package://`` URIs resolve into its ``cmeel.prefix/share``
folder (:func:`solver.robots.share_folder`).
"""

from __future__ import annotations

import pathlib

import yourdfpy

from solver.robots import share_folder


def load_urdf(urdf_path: pathlib.Path) -> yourdfpy.URDF:
    """Loads a URDF with its visual meshes.

    Args:
        urdf_path: URDF file; ``package://`` URIs in it resolve into the wheel's share
            folder, other mesh paths relative to the file.

    Returns:
        The model, with its visual scene graph built at the zero configuration.
    """

    def resolve(fname: str) -> str:  # yourdfpy calls it with the keyword fname=
        if fname.startswith("package://"):
            return str(share_folder() / fname.removeprefix("package://"))
        return yourdfpy.filename_handler_magic(fname, dir=urdf_path.parent)

    return yourdfpy.URDF.load(urdf_path, filename_handler=resolve)
