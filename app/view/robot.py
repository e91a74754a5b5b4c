"""The robot in the 3D scene: its URDF's meshes, posed by the controller's Pinocchio model.

A frame per joint of the controller's reduced model (the controlled joints: every other joint
is locked at zero), nested as its kinematic tree and placed by Pinocchio's parent-to-joint
placements ``data.liMi``; under each, a frame per link it carries (the model's body frames, at
their placements) holding the link's visual meshes. The world frame is the URDF's root link
(Baxter's ``base``). The ghost, a second :class:`RobotView`, draws the same meshes faint: the
commanded configuration of a simulated arm that lags it.
"""

from __future__ import annotations

import functools
import pathlib

import numpy as np
import pinocchio as pin
import viser
import yourdfpy

from solver.robot import RobotModel
from solver.robots import share_folder

ROOT = "/robot"
GHOST_COLOR = (150, 175, 215)
GHOST_OPACITY = 0.3


class RobotView:
    """The robot's meshes on the scene, moved with its configuration.

    Args:
        server: Server to draw on.
        robot: The controller's robot: its reduced model places the meshes of its URDF.
        root: The scene node it hangs under.
        ghost: Draws the links the controlled joints move, faint and one colour, without shadows,
            hidden until shown.

    Attributes:
        bounds: (2, 3) lower and upper corners of the meshes at the zero configuration [m].
    """

    def __init__(self, server: viser.ViserServer, robot: RobotModel, root: str = ROOT, ghost: bool = False) -> None:
        self._server = server
        self._model = robot.model
        self._data = self._model.createData()  # the viewer's own: the controller's is the session's
        pin.forwardKinematics(self._model, self._data, pin.neutral(self._model))
        scene = server.scene
        self._root = scene.add_frame(root, show_axes=False, visible=not ghost)
        joint_nodes = [root]
        self._joints: list[viser.FrameHandle] = []
        for j in range(1, self._model.njoints):
            joint_nodes.append(f"{joint_nodes[self._model.parents[j]]}/{self._model.names[j]}")
            self._joints.append(scene.add_frame(joint_nodes[j], show_axes=False, **_pose(self._data.liMi[j])))
        link_nodes, moving = {}, set()
        for frame in self._model.frames:
            if frame.type == pin.FrameType.BODY:
                link_nodes[frame.name] = f"{joint_nodes[frame.parentJoint]}/{frame.name}"
                scene.add_frame(link_nodes[frame.name], show_axes=False, **_pose(frame.placement))
                if frame.parentJoint > 0:
                    moving.add(frame.name)
        urdf = _load_urdf(robot.urdf_path)
        graph = urdf.scene.graph
        for node in graph.nodes_geometry:
            link = graph.transforms.parents[node]
            if ghost and link not in moving:
                continue  # the ghost is the controlled joints' links only: the rest never lags
            transform, geometry = graph.get(frame_to=node, frame_from=link)
            # Baking the transform in keeps any mesh scale from the URDF.
            mesh = urdf.scene.geometry[geometry].copy()
            mesh.apply_transform(transform)
            name = f"{link_nodes[link]}/{node}"
            if ghost:
                scene.add_mesh_simple(
                    name, mesh.vertices, mesh.faces, color=GHOST_COLOR, opacity=GHOST_OPACITY, cast_shadow=False
                )
            else:
                scene.add_mesh_trimesh(name, mesh)
        self.bounds = urdf.scene.bounds

    def show(self, q: np.ndarray) -> None:
        """Shows the robot at a configuration: one pose message per joint that moved (a revolute
        joint turns its frame, a prismatic one shifts it).

        Args:
            q: Positions of the controlled joints, in the model's order ([rad] for revolute,
                [m] for prismatic joints).

        Raises:
            ValueError: If ``q`` does not have one value per controlled joint.
        """
        q = np.asarray(q, dtype=float)
        if q.shape != (self._model.nq,):
            raise ValueError(f"q has shape {q.shape}, expected ({self._model.nq},)")
        pin.forwardKinematics(self._model, self._data, q)
        if not self._root.visible:
            self._root.visible = True
        with self._server.atomic():
            for j, frame in enumerate(self._joints, start=1):
                pose = _pose(self._data.liMi[j])
                frame.wxyz, frame.position = pose["wxyz"], pose["position"]

    def hide(self) -> None:
        """Hides the robot (the ghost when the simulated arm is where it was commanded)."""
        if self._root.visible:
            self._root.visible = False


def _pose(placement: pin.SE3) -> dict[str, np.ndarray]:
    """A node's ``wxyz`` and ``position`` [m] for a Pinocchio placement."""
    x, y, z, w = pin.Quaternion(placement.rotation).coeffs()
    return {"wxyz": np.array([w, x, y, z]), "position": placement.translation.copy()}


@functools.cache
def _load_urdf(urdf_path: pathlib.Path) -> yourdfpy.URDF:
    """Loads a URDF with its visual meshes, its visual scene graph built at the zero configuration.

    ``package://`` URIs resolve into the example-robot-data wheel's share folder
    (:func:`solver.robots.share_folder`), other mesh paths relative to the file.
    """

    def resolve(fname: str) -> str:  # yourdfpy calls it with the keyword fname=
        if fname.startswith("package://"):
            return str(share_folder() / fname.removeprefix("package://"))
        return yourdfpy.filename_handler_magic(fname, dir=urdf_path.parent)

    return yourdfpy.URDF.load(urdf_path, filename_handler=resolve)
