"""The peers, one per cold process: ``python benchmarks/peers.py TOOL INPUT OUTPUT [options]``.

Tools
-----
meshlib-shell
    MeshLib ``WeightedShell.meshShell(mesh, vertWeights, ParametersMetric)``: the iso-surface at
    ``params.offset`` of (Euclidean distance to the surface − weight), the weight given per vertex and
    interpolated linearly over each triangle, i.e. the boundary of the union of balls of radius
    ``offset + w(p)`` centred on the surface. Our radii come from ``--fields F.npz`` (samples and
    radius of our run): each mesh vertex takes the radius of its nearest sample; ``offset`` = the
    smallest of these radii, weight = radius − offset, ``dist.maxWeight`` = the largest weight,
    ``dist.maxWeightGrad`` = the largest gradient of the interpolated weight over the triangles.
meshlib-offset
    MeshLib ``offsetMesh(MeshPart, offset, OffsetParameters)`` (OpenVDB distance volume and dual
    marching cubes); sign detection OpenVDB for closed meshes, HoleWindingRule for open ones.
pymeshlab-uniform
    pymeshlab ``generate_resampled_uniform_mesh(cellsize=PureValue, offset=PureValue)``: signed distance
    field and marching cubes.

Each writes OUTPUT (STL) and, with ``--report``, a JSON file with the time of the library call alone,
the output triangles and the parameters used. Lengths in mm.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def vertex_radii(vertices, fields_path):
    """Radius of the nearest sample of our run at each vertex.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    fields_path : str
        NPZ written by ``varoffset --fields`` (needs ``samples`` (N, 3) mm and ``radius`` (N,) mm).

    Returns
    -------
    (n,) float64, mm
    """
    import numpy as np
    from scipy.spatial import cKDTree

    with np.load(fields_path) as fields:
        samples = np.asarray(fields["samples"], dtype=np.float64)
        radius = np.asarray(fields["radius"], dtype=np.float64)
    _, nearest = cKDTree(samples).query(vertices)
    return radius[nearest]


def max_weight_gradient(vertices, faces, weights):
    """Largest gradient magnitude of the weight interpolated linearly over the triangles.

    Parameters
    ----------
    vertices : (n, 3) float, mm
    faces : (m, 3) int
    weights : (n,) float, mm

    Returns
    -------
    float
        Dimensionless (mm per mm); 0 for constant weights. Degenerate triangles are ignored.
    """
    import numpy as np

    p0, p1, p2 = (vertices[faces[:, i]] for i in range(3))
    w0, w1, w2 = (weights[faces[:, i]] for i in range(3))
    e1, e2 = p1 - p0, p2 - p0
    normal = np.cross(e1, e2)
    area2 = np.einsum("ij,ij->i", normal, normal)
    ok = area2 > 1e-18
    # gradient of the linear interpolant: ((w1-w0) (n x e2) + (w2-w0) (e1 x n)) / |n|^2
    grad = ((w1 - w0)[:, None] * np.cross(normal, e2) + (w2 - w0)[:, None] * np.cross(e1, normal))
    magnitude = np.linalg.norm(grad[ok], axis=1) / area2[ok]
    return float(magnitude.max()) if magnitude.size else 0.0


def run_meshlib_shell(args) -> dict:
    import numpy as np
    from meshlib import mrmeshnumpy, mrmeshpy

    mesh = mrmeshpy.loadMesh(args.input)
    vertices = mrmeshnumpy.getNumpyVerts(mesh).astype(np.float64)
    faces = mrmeshnumpy.getNumpyFaces(mesh.topology)
    radii = vertex_radii(vertices, args.fields)
    offset = float(radii.min())
    weights = radii - offset
    grad = max_weight_gradient(vertices, faces, weights)
    vert_weights = mrmeshpy.VertScalars(mrmeshpy.std_vector_float(weights.astype(np.float32).tolist()))
    params = mrmeshpy.WeightedShell.ParametersMetric()
    params.voxelSize = args.voxel_size
    params.offset = offset
    params.dist.maxWeight = float(weights.max())
    params.dist.maxWeightGrad = 1.01 * grad + 1e-6  # a bound, slightly above the true value
    start = time.perf_counter()
    result = mrmeshpy.WeightedShell.meshShell(mesh, vert_weights, params)
    call_s = time.perf_counter() - start
    mrmeshpy.saveMesh(result, args.output)
    return {"call_s": call_s, "triangles": result.topology.numValidFaces(),
            "params": {"voxelSize": args.voxel_size, "offset": offset, "maxWeight": float(weights.max()),
                       "maxWeightGrad": params.dist.maxWeightGrad, "radius_min": offset,
                       "radius_max": float(radii.max()), "vertices": int(len(vertices))}}


def run_meshlib_offset(args) -> dict:
    from meshlib import mrmeshpy

    mesh = mrmeshpy.loadMesh(args.input)
    params = mrmeshpy.OffsetParameters()
    params.voxelSize = args.voxel_size
    open_mesh = mesh.topology.findNumHoles() > 0
    if open_mesh:
        params.signDetectionMode = mrmeshpy.SignDetectionMode.HoleWindingRule
    start = time.perf_counter()
    result = mrmeshpy.offsetMesh(mrmeshpy.MeshPart(mesh), args.offset, params)
    call_s = time.perf_counter() - start
    mrmeshpy.saveMesh(result, args.output)
    return {"call_s": call_s, "triangles": result.topology.numValidFaces(),
            "params": {"voxelSize": args.voxel_size, "offset": args.offset,
                       "signDetectionMode": str(params.signDetectionMode)}}


def run_pymeshlab_uniform(args) -> dict:
    import pymeshlab

    meshset = pymeshlab.MeshSet()
    meshset.load_new_mesh(args.input)
    start = time.perf_counter()
    meshset.generate_resampled_uniform_mesh(cellsize=pymeshlab.PureValue(args.voxel_size),
                                            offset=pymeshlab.PureValue(args.offset))
    call_s = time.perf_counter() - start
    meshset.save_current_mesh(args.output)
    return {"call_s": call_s, "triangles": meshset.current_mesh().face_number(),
            "params": {"cellsize": args.voxel_size, "offset": args.offset}}


TOOLS = {
    "meshlib-shell": run_meshlib_shell,
    "meshlib-offset": run_meshlib_offset,
    "pymeshlab-uniform": run_pymeshlab_uniform,
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="peers.py", description=__doc__.split("\n")[0])
    parser.add_argument("tool", choices=sorted(TOOLS))
    parser.add_argument("input", help="mesh (STL, mm)")
    parser.add_argument("output", help="offset mesh (STL)")
    parser.add_argument("--voxel-size", type=float, required=True, metavar="MM")
    parser.add_argument("--offset", type=float, metavar="MM", help="constant offset (meshlib-offset, pymeshlab-uniform)")
    parser.add_argument("--fields", metavar="F.npz", help="our run's fields: samples and radius (meshlib-shell)")
    parser.add_argument("--report", metavar="R.json")
    args = parser.parse_args(argv)
    if args.tool == "meshlib-shell" and not args.fields:
        parser.error("meshlib-shell needs --fields F.npz (samples and radius of our run)")
    if args.tool != "meshlib-shell" and args.offset is None:
        parser.error(f"{args.tool} needs --offset MM")
    report = {"tool": args.tool, **TOOLS[args.tool](args)}
    if args.report:
        with open(args.report, "w") as handle:
            json.dump(report, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
