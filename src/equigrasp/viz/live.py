"""``equigrasp view FILE --live``: the same grasps in a viser scene served on 127.0.0.1.

viser (``pip install 'equigrasp[live]'``) serves its browser client from its own wheel, so this
works offline too. A slider picks the grasp; the link meshes move to its forward kinematics.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch
import trimesh
from scipy.spatial.transform import Rotation

from equigrasp.errors import InvalidInputError, require
from equigrasp.grasp import Grasp

OBJECT_RGB = (217, 140, 64)
RGB = {True: (90, 164, 105), False: (192, 100, 90), None: (140, 166, 204)}


def _wxyz(R: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


class LiveViewer:
    """A viser server showing one grasp at a time (``show(i)``); ``stop()`` ends it."""

    def __init__(self, grasps: Grasp, object_mesh: trimesh.Trimesh, *,
                 results: Mapping[str, Sequence] | None = None, host: str = "127.0.0.1", port: int = 8080):
        try:
            import viser
        except ImportError as e:
            raise InvalidInputError("--live needs viser: pip install 'equigrasp[live]' "
                                    "(or write the offline page without --live)") from e
        from equigrasp.hands import get_hand

        require(len(grasps) >= 1, "there are no grasps to show")
        self.grasps, self.results = grasps, dict(results or {})
        for key, values in self.results.items():
            require(len(values) == len(grasps), f"results[{key!r}] has {len(values)} values for {len(grasps)} grasps")
        hand = get_hand(grasps.hand)
        meshes = hand.link_meshes()
        g = grasps.to(torch.float64)
        with torch.no_grad():
            T = hand.forward_kinematics(g.rotation, g.translation, g.joints).numpy()
        self.link_poses = {name: T[:, hand.link_index(name)] for name in meshes}  # name -> (B, 4, 4)
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.server.scene.set_up_direction("+z")
        self.server.scene.add_mesh_simple("/object", np.asarray(object_mesh.vertices, np.float32),
                                          np.asarray(object_mesh.faces, np.uint32), color=OBJECT_RGB)
        self.handles = {name: self.server.scene.add_mesh_simple(
            f"/hand/{name.replace(':', '_')}", np.asarray(mesh.vertices, np.float32),
            np.asarray(mesh.faces, np.uint32), color=RGB[None], side="double")
            for name, mesh in meshes.items()}
        self.slider = self.server.gui.add_slider("grasp", 0, len(grasps) - 1, 1, 0)
        self.text = self.server.gui.add_markdown("")
        self.slider.on_update(lambda _: self.show(int(self.slider.value)))
        self.current = -1
        self.show(0)

    @property
    def port(self) -> int:
        return self.server.get_port()

    def show(self, index: int) -> None:
        require(0 <= index < len(self.grasps), f"grasp {index} is out of range 0..{len(self.grasps) - 1}")
        success = self.results.get("success")
        colour = RGB[None if success is None else bool(success[index])]
        with self.server.atomic():
            for name, handle in self.handles.items():
                T = self.link_poses[name][index]
                handle.position, handle.wxyz = T[:3, 3], _wxyz(T[:3, :3])
                handle.color = colour
        lines = [f"**grasp {index}** of {len(self.grasps)} ({self.grasps.hand})"]
        lines += [f"- {key}: {values[index]}" for key, values in self.results.items()]
        self.text.content = "\n".join(lines)
        self.current = index

    def stop(self) -> None:
        self.server.stop()
