"""Post-processing of the raw marching cubes mesh with MeshLab's own filters.

The core's post-processing (``varoffset_core.postprocess``) with MeshLab doing
the work, so a MeshLab user recognises every step and gets the same checks:

1. Shells that hold no part are dropped (the core's ``drop_severed_shells``).
2. ``meshing_decimation_quadric_edge_collapse`` with ``preservetopology`` and
   ``preservenormal`` down to ``target_faces``. MeshLab's filter takes no error
   bound, so the result is measured instead, with
   ``compute_scalar_by_distance_from_another_mesh_per_vertex`` both ways
   (lengths as ``pymeshlab.PureValue`` in mm), and with
   ``compute_selection_by_self_intersections_per_face`` together with the
   core's ``self_intersecting_faces`` (MeshLab's test passes over faces that
   share a vertex, so a fan folded flat onto itself goes unseen by it and is
   caught by the core's). Where a vertex is
   farther than the core's decimation share of ``max_error`` from the other
   surface or a face crosses another (slit walls lie half a voxel apart), the
   raw mesh around that spot is frozen and decimation is run again on the
   rest only (``selected=True``), so the face count stays at the target.
3. ``apply_coord_laplacian_smoothing`` (uniform weights, one step per
   iteration), each vertex then held within the core's smoothing share of
   ``max_error`` of where decimation left it, as the core's smoothing does, and
   put back around any face the smoothing made cross another (the crossing
   faces found as in 2 and grown by one ring of faces).
4. The core's final checks (``check_offset_mesh``): one closed, outward shell
   per body, no self-intersections, the part inside.

Everything runs in a private ``MeshSet``; the caller's set is not touched.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from varoffset_core.mesh_checks import self_intersecting_faces
from varoffset_core.postprocess import (DECIMATION_SHARE, SMOOTHING_SHARE, check_offset_mesh, drop_severed_shells,
                                        ring_around)
from varoffset_core.progress import report

DECIMATION_ROUNDS = 4
FREEZE_RADIUS_VOXELS = 3.0
SMOOTHING_UNDO_ROUNDS = 4


class MeshLabPostprocess(NamedTuple):
    """The finished offset mesh and what was done to it.

    Attributes
    ----------
    vertices : (n, 3) float64, mm
    faces : (m, 3) int64
    severed_pieces : int
        Shells dropped because they hold no part.
    severed_volume : float, mm³
    decimation_error : float, mm
        Largest distance of a vertex of the raw mesh to the decimated surface or
        of a decimated vertex to the raw surface.
    decimation_rounds : int
        Decimation runs made (more than one when spots had to be frozen).
    frozen_faces : int
        Raw faces kept out of the last decimation run.
    smoothing_reverted : int
        Vertices put back where smoothing made faces cross.
    checks : dict
        What ``check_offset_mesh`` returned (``shells``, ``genus``, ``volume``,
        ``part_inside_fraction``).
    topology : dict
        MeshLab's ``get_topological_measures`` of the result.
    notes : list of str
    """

    vertices: np.ndarray
    faces: np.ndarray
    severed_pieces: int
    severed_volume: float
    decimation_error: float
    decimation_rounds: int
    frozen_faces: int
    smoothing_reverted: int
    checks: dict
    topology: dict
    notes: list


def _mesh_set_with(vertices, faces, name):
    import pymeshlab

    scratch = pymeshlab.MeshSet()
    scratch.add_mesh(pymeshlab.Mesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int32)),
                     name)
    return scratch


def _arrays(mesh):
    return mesh.vertex_matrix().astype(np.float64), mesh.face_matrix().astype(np.int64)


def _distance_to(scratch, measured_id: int, reference_id: int, cap: float) -> np.ndarray:
    """Unsigned distance (mm) of each vertex of one layer to the surface of another, capped at ``cap``."""
    import pymeshlab

    scratch.compute_scalar_by_distance_from_another_mesh_per_vertex(
        measuremesh=measured_id, refmesh=reference_id, signeddist=False, maxdist=pymeshlab.PureValue(cap))
    return np.minimum(scratch.mesh(measured_id).vertex_scalar_array(), cap)


def _crossing_faces(scratch) -> np.ndarray:
    """Faces of the current layer that cross another face, by MeshLab's test or the core's, (m,) bool."""
    scratch.compute_selection_by_self_intersections_per_face()
    mesh = scratch.current_mesh()
    crossing = mesh.face_selection_array().astype(bool)
    scratch.set_selection_none()
    return crossing | self_intersecting_faces(mesh.vertex_matrix(), mesh.face_matrix())


def _crossing_and_ring(vertices, faces):
    """Crossing faces, (m,) bool, and the vertices of those faces and of the faces around them, (n,) bool."""
    scratch = _mesh_set_with(vertices, faces, "smoothed")
    crossing = _crossing_faces(scratch)
    if not crossing.any():
        return crossing, np.zeros(len(vertices), bool)
    return crossing, ring_around(faces, crossing, len(vertices))


def decimate_with_meshlab(vertices, faces, target_faces: int, error_bound: float, voxel_size: float):
    """MeshLab's quadric edge collapse to a face count, redone around spots that break the bound or cross.

    Parameters
    ----------
    vertices : (n, 3) float, mm
        A closed two-manifold mesh.
    faces : (m, 3) int
    target_faces : int
    error_bound : float, mm
        Largest vertex-to-surface distance allowed, both ways.
    voxel_size : float, mm
        Sets the radius of the frozen neighbourhoods.

    Returns
    -------
    vertices : (n', 3) float64, mm
    faces : (m', 3) int64
    error : float, mm
        Largest vertex-to-surface distance between raw and decimated mesh.
    crossing : (m',) bool
        Faces that still cross another.
    rounds : int
    frozen_faces : int
    """
    import pymeshlab
    from scipy.spatial import cKDTree

    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) <= target_faces:
        scratch = _mesh_set_with(vertices, faces, "raw")
        return vertices, faces, 0.0, _crossing_faces(scratch), 0, 0
    frozen_vertex = np.zeros(len(vertices), bool)
    radius = FREEZE_RADIUS_VOXELS * voxel_size
    centres = cKDTree(vertices)
    for rounds in range(1, DECIMATION_ROUNDS + 1):
        frozen_face = frozen_vertex[faces].any(axis=1)
        scratch = pymeshlab.MeshSet()
        scratch.add_mesh(pymeshlab.Mesh(vertices, faces.astype(np.int32)), "raw")
        scratch.add_mesh(pymeshlab.Mesh(vertices, faces.astype(np.int32),
                                        f_scalar_array=frozen_face.astype(np.float64)), "decimated")
        free_target = target_faces - int(frozen_face.sum())
        if frozen_face.any():
            scratch.compute_selection_by_condition_per_face(condselect="fq < 0.5")
        scratch.meshing_decimation_quadric_edge_collapse(
            targetfacenum=max(free_target, 1), preservetopology=True, preservenormal=True, optimalplacement=True,
            qualitythr=0.3, autoclean=True, selected=bool(frozen_face.any()))
        scratch.set_selection_none()
        dv, df = _arrays(scratch.mesh(1))
        raw_far = _distance_to(scratch, 0, 1, 2 * error_bound)
        decimated_far = _distance_to(scratch, 1, 0, 2 * error_bound)
        scratch.set_current_mesh(1)
        crossing = _crossing_faces(scratch)
        error = float(max(raw_far.max(), decimated_far.max()))
        if error <= error_bound and not crossing.any():
            break
        if rounds == DECIMATION_ROUNDS:
            break
        spots = np.concatenate([vertices[raw_far > error_bound], dv[decimated_far > error_bound],
                                dv[df[crossing]].reshape(-1, 3)])
        for near in centres.query_ball_point(spots, radius):
            frozen_vertex[near] = True
    return dv, df, error, crossing, rounds, int(frozen_face.sum())


def smooth_with_meshlab(vertices, faces, iterations: int, max_displacement: float):
    """MeshLab's Laplacian smoothing, each vertex kept within a distance, undone where faces cross.

    Parameters
    ----------
    vertices : (n, 3) float, mm
        A mesh without self-intersections.
    faces : (m, 3) int
    iterations : int
    max_displacement : float, mm

    Returns
    -------
    vertices : (n, 3) float64, mm
    crossing : (m,) bool
        Faces that still cross another.
    reverted : int
        Vertices put back where they were.
    """
    original = np.asarray(vertices, dtype=np.float64)
    faces32 = np.asarray(faces, dtype=np.int32)
    smoothed = original.copy()
    for _ in range(iterations):
        scratch = _mesh_set_with(smoothed, faces32, "smoothed")
        scratch.apply_coord_laplacian_smoothing(stepsmoothnum=1, boundary=True, cotangentweight=False)
        moved = scratch.current_mesh().vertex_matrix() - original
        length = np.linalg.norm(moved, axis=1, keepdims=True)
        smoothed = original + moved * np.minimum(1.0, max_displacement / np.maximum(length, 1e-300))
    reverted = np.zeros(len(original), bool)
    crossing, ring = _crossing_and_ring(smoothed, faces32)
    for _ in range(SMOOTHING_UNDO_ROUNDS):
        if not crossing.any():
            break
        reverted |= ring
        smoothed[reverted] = original[reverted]
        crossing, ring = _crossing_and_ring(smoothed, faces32)
    return smoothed, crossing, int(reverted.sum())


def postprocess_with_meshlab(vertices, faces, part_vertices, target_faces: int, max_error: float,
                             smooth_iterations: int, require_all_inside: bool, voxel_size: float,
                             progress=None) -> MeshLabPostprocess:
    """Drop severed shells, decimate and smooth with MeshLab, then run the core's checks.

    Parameters
    ----------
    vertices : (n, 3) float, mm
        Marching cubes output (``compute_offset`` with ``postprocess=False``).
    faces : (m, 3) int
    part_vertices : (k, 3) float, mm
        Vertices of the part, which must end up inside (they also tell the
        shells that hold the part from severed ones).
    target_faces : int
    max_error : float, mm
        Surface deviation allowed to decimation and smoothing together.
    smooth_iterations : int
    require_all_inside : bool
        True for watertight input; else 99% of the part vertices suffice.
    voxel_size : float, mm
    progress : callable, optional
        ``progress("postprocess", fraction)``.

    Returns
    -------
    MeshLabPostprocess

    Raises
    ------
    varoffset_core.GeometryCheckError
        If the result is not closed and outward, crosses itself or leaves part of the part outside.
    """
    notes = []
    part_vertices = np.asarray(part_vertices, dtype=np.float64)
    report(progress, "postprocess", 0.0)
    vertices, faces, severed, severed_volume = drop_severed_shells(vertices, faces, part_vertices)
    report(progress, "postprocess", 0.15)
    bound = DECIMATION_SHARE * max_error
    dv, df, error, crossing, rounds, frozen = decimate_with_meshlab(vertices, faces, target_faces, bound, voxel_size)
    if rounds > 1:
        notes.append(f"decimation redone {rounds - 1} time(s) with {frozen} raw faces kept around spots that "
                     f"crossed or strayed more than {bound:.3g} mm")
    if error > bound:
        notes.append(f"decimation error {error:.3g} mm is above its share {bound:.3g} mm of --max-error")
    report(progress, "postprocess", 0.6)
    reverted = 0
    if smooth_iterations > 0 and not crossing.any():
        dv, crossing, reverted = smooth_with_meshlab(dv, df, smooth_iterations, SMOOTHING_SHARE * max_error)
        if reverted:
            notes.append(f"smoothing undone at {reverted} vertices where it made faces cross")
    report(progress, "postprocess", 0.8)
    checks = check_offset_mesh(dv, df, part_vertices, require_all_inside)
    topology = _mesh_set_with(dv, df, "offset").get_topological_measures()
    report(progress, "postprocess", 1.0)
    return MeshLabPostprocess(dv, df, severed, severed_volume, error, rounds, frozen, reverted, checks, topology,
                              notes)
