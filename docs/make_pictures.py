"""Draw the README's picture of a part and its offset (needs matplotlib).

    .venv/bin/python docs/make_pictures.py

Writes ``docs/images/rib_section_offset.png``: the rib section and its
variable offset in 3D, and their cross-section at y = 0, where the slits
along the medial axis show as thin cuts between the ribs and at the corners.
"""

from pathlib import Path
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402
import numpy as np  # noqa: E402
import trimesh  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from varoffset_core import OffsetParams, compute_offset  # noqa: E402


def shaded(ax, mesh, color, alpha, light=(0.3, -0.6, 0.75)):
    tri = mesh.triangles
    normals = mesh.face_normals
    light = np.asarray(light) / np.linalg.norm(light)
    shade = 0.35 + 0.65 * np.clip(normals @ light, 0, 1)
    rgb = np.clip(shade[:, None] * np.asarray(matplotlib.colors.to_rgb(color))[None], 0, 1)
    ax.add_collection3d(Poly3DCollection(tri, facecolors=rgb, edgecolors="none", alpha=alpha))


def section(ax, mesh, y, **style):
    lines = trimesh.intersections.mesh_plane(mesh, [0, 1, 0], [0, y, 0])
    for seg in lines:
        ax.plot(seg[:, 0], seg[:, 2], **style)


def main():
    part = trimesh.load(ROOT / "examples" / "rib_section.stl")
    result = compute_offset(part, OffsetParams(resolution=256))
    offset = result.mesh
    fig = plt.figure(figsize=(13, 5.2))
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    half = offset.copy()
    half.update_faces(half.triangles_center[:, 1] < 0)
    shaded(ax, part, "#d95f02", 1.0)
    shaded(ax, half, "#1f78b4", 0.35)
    lo, hi = offset.bounds
    c, r = (lo + hi) / 2, (hi - lo).max() / 2
    ax.set_xlim(c[0] - r, c[0] + r), ax.set_ylim(c[1] - r, c[1] + r), ax.set_zlim(c[2] - r, c[2] + r)
    ax.view_init(22, -62)
    ax.set_axis_off()
    ax.set_title("rib section (orange) and its variable offset (blue, cut open at y = 0)")
    ax2 = fig.add_subplot(1, 2, 2)
    section(ax2, offset, 0.0, color="#1f78b4", lw=1.2)
    section(ax2, part, 0.0, color="#d95f02", lw=2.0)
    ax2.set_aspect("equal")
    ax2.set_xlabel("x (mm)")
    ax2.set_ylabel("z (mm)")
    rep = result.report
    ax2.set_title(f"section y = 0: slits along the medial axis; thickness {rep['thickness']['median']:.1f} mm "
                  f"→ radius {rep['radius']['median']:.0f} mm")
    out = ROOT / "docs" / "images" / "rib_section_offset.png"
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    print("wrote", out)


if __name__ == "__main__":
    main()
