"""The 3D scene of a flight as a PNG: surface, tag, reference path, path flown, force arrows.

Input: the arrays of ``uam_sim.eval.bag_eval.bag_arrays`` (or ``RunLog.arrays()``):
``t_s``, ``tool_w`` (N, 3), ``h_true`` (N, 3: the force the tool applies, in V) and the
scenario (surface plane, tag, ``R_v``, the trajectory). The path is coloured by the contact
force ``h_z`` (``uam_common.scene.force_color``, blue 0 N, green h*, red 2 h*); an arrow
every ``ARROW_PERIOD_S`` in contact shows the force on the UAM (``-R_v h``, 0.02 m/N, as the
``contact_force`` marker).
"""

from typing import Mapping, Optional

import matplotlib
matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from uam_common.scene import FORCE_ARROW_M_PER_N, force_color  # noqa: E402
from uam_sim.world.scene import (plane_frame, project_on_plane,  # noqa: E402
                                 reference_path_w)

ARROW_PERIOD_S = 0.5


def h_z_of(a: Mapping[str, np.ndarray]) -> np.ndarray:
    """Return the contact force along z_v (N) of the arrays (``h_z`` or ``h_true[:, 2]``)."""
    return np.asarray(a['h_z'] if 'h_z' in a else a['h_true'][:, 2], dtype=float)


def surface_geometry(scn):
    """Return ``(origin, R)`` of the surface patch: the tag centre on the plane, z = normal."""
    s = scn.plant.surface
    origin = project_on_plane(np.asarray(scn.tag_center_w, dtype=float), s.point_w, s.normal_w)
    return origin, plane_frame(s.normal_w)


def write_scene_3d(a: Mapping[str, np.ndarray], scn, path: str,
                   title: Optional[str] = None) -> str:
    """Write the 3D scene PNG to ``path`` and return ``path``."""
    h_star = float(np.asarray(scn.controller.get('h_star', [0, 0, 5.0]))[2])
    s = scn.plant.surface
    origin, R = surface_geometry(scn)
    tool = np.asarray(a['tool_w'], dtype=float)
    ok = np.all(np.isfinite(tool), axis=1)
    ref = reference_path_w(scn.mission.trajectory, scn.tag_center_w, scn.R_v, s.point_w,
                           s.normal_w)
    # The patch: the part of the plane under what flew (the path, the reference, the tag).
    content = np.vstack([tool[ok], ref, np.asarray(scn.tag_center_w, dtype=float)[None]])
    in_plane = (content - origin) @ R[:, :2]
    lo_uv, hi_uv = in_plane.min(axis=0) - 0.1, in_plane.max(axis=0) + 0.1
    fig = plt.figure(figsize=(8.0, 6.4))
    ax = fig.add_subplot(projection='3d')
    u, v = np.meshgrid([lo_uv[0], hi_uv[0]], [lo_uv[1], hi_uv[1]])
    patch = origin[:, None, None] + R[:, 0, None, None] * u + R[:, 1, None, None] * v
    ax.plot_surface(patch[0], patch[1], patch[2], color='0.75', alpha=0.3, linewidth=0)
    ts = scn.camera.tag_size_m / 2
    corners = np.array([[-ts, -ts], [ts, -ts], [ts, ts], [-ts, ts], [-ts, -ts]])
    tag_R = np.asarray(scn.tag_R_w)
    tag = np.asarray(scn.tag_center_w) + corners @ tag_R[:, :2].T
    ax.plot(tag[:, 0], tag[:, 1], tag[:, 2], 'k-', lw=2.0, label='tag')
    ref = ref + 0.002 * R[:, 2]
    ax.plot(ref[:, 0], ref[:, 1], ref[:, 2], color='#e6b800', lw=1.5, ls='--',
            label='reference path (p* on the surface)')
    h_z = h_z_of(a)
    colors = [force_color(f if np.isfinite(f) else 0.0, h_star) for f in h_z]
    for i in range(1, len(tool)):
        if ok[i] and ok[i - 1]:
            ax.plot(tool[i - 1:i + 1, 0], tool[i - 1:i + 1, 1], tool[i - 1:i + 1, 2],
                    color=colors[i], lw=1.2)
    ax.plot([], [], color=force_color(h_star, h_star), label='tool tip path (colour: force)')
    t = np.asarray(a['t_s'], dtype=float)
    h = np.asarray(a['h_true'], dtype=float) if 'h_true' in a else None
    if h is not None and len(t):
        next_t = -np.inf
        for i in range(len(t)):
            if t[i] < next_t or not ok[i] or not np.all(np.isfinite(h[i])) or h_z[i] < 0.5:
                continue
            next_t = t[i] + ARROW_PERIOD_S
            f_w = -np.asarray(scn.R_v) @ h[i] * FORCE_ARROW_M_PER_N
            ax.quiver(tool[i, 0], tool[i, 1], tool[i, 2], f_w[0], f_w[1], f_w[2],
                      color='#d62728', linewidth=1.0, arrow_length_ratio=0.25)
        ax.plot([], [], color='#d62728', label=f'contact force on the UAM '
                f'({FORCE_ARROW_M_PER_N * 100:g} cm/N)')
    pts = np.vstack([patch.reshape(3, -1).T, content])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    mid, span = (lo + hi) / 2, max(float((hi - lo).max()), 0.2) / 2
    ax.set_xlim(mid[0] - span, mid[0] + span)
    ax.set_ylim(mid[1] - span, mid[1] + span)
    ax.set_zlim(mid[2] - span, mid[2] + span)
    ax.set_xlabel('x [m]')
    ax.set_ylabel('y [m]')
    ax.set_zlabel('z [m]')
    ax.set_title(title or 'The flight in 3D (world frame)')
    ax.legend(fontsize=7, loc='upper left')
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
