"""The variable offset as a filter on a ``pymeshlab.MeshSet``.

The filter converts the current layer to arrays, runs the core's whole
pipeline (``varoffset_core.compute_offset`` with the caller's parameters, so
its post-processing, its checks and its report are those of the ``varoffset``
command) and adds only what is MeshLab's, as layers:

``variable_offset``
    The offset solid, the mesh ``varoffset -o`` writes: closed, outward surfaces
    around the part (one per body, unless they merge), cut by the slits along
    the outer medial axis (mm).
``inner_offset``
    The inner offset surface, when ``inner_offset`` is given.
``medial_axis``
    The cut: the centre of every slit voxel as a magenta point cloud, with the
    distance to the part (mm) as per-vertex quality.

On the input layer the wall thickness (mm) becomes the per-vertex quality and
the vertex colour (red thin, blue thick), so MeshLab shows the thickness map.
Every result is computed before the set is touched, and layers added before a
failure are removed again, so an error leaves the set as it was.

Besides the core's stages, ``progress`` hears ``MESHLAB_STAGES``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from varoffset_core.progress import report

LAYER_OFFSET = "variable_offset"
LAYER_INNER = "inner_offset"
LAYER_MEDIAL = "medial_axis"
THICKNESS_ATTRIBUTE = "thickness_mm"
THICKNESS_COLORMAP = "RGB"
MEDIAL_COLOR = (1.0, 0.0, 1.0, 1.0)  # magenta: not a colour of the thickness map
MESHLAB_STAGES = ("thickness_map", "layers")
"""The filter's stages after the core's (``varoffset_core.progress.STAGES``): the thickness at the part's
vertices, then the new layers and the colours."""


class VariableOffsetRun(NamedTuple):
    """What ``run_variable_offset`` added to the set.

    Attributes
    ----------
    offset_id : int
        Layer ``variable_offset``.
    inner_id : int or None
        Layer ``inner_offset``.
    medial_id : int or None
        Layer ``medial_axis`` (None without a cut or when no voxel was cut).
    input_id : int
        The layer the offset was made from; it now holds the thickness.
    report : dict
        The core's report (``compute_offset``'s, as the ``varoffset`` command writes it);
        ``output`` describes the layer ``variable_offset``.
    """

    offset_id: int
    inner_id: int | None
    medial_id: int | None
    input_id: int
    report: dict


class _Layers(NamedTuple):
    offset: tuple
    inner: tuple | None
    medial: tuple | None
    thickness: np.ndarray
    report: dict


def _input_arrays(ms):
    """Vertices (n, 3) float64 in world coordinates and faces (m, 3) int64 of the current layer."""
    import pymeshlab

    from varoffset_core import InputError

    if not isinstance(ms, pymeshlab.MeshSet):
        raise InputError(f"apply_variable_offset needs a pymeshlab.MeshSet, got a {type(ms).__name__} — "
                         "make one with pymeshlab.MeshSet() and load the part into it")
    if ms.mesh_number() == 0:
        raise InputError("the MeshSet holds no mesh — load the part first, e.g. ms.load_new_mesh('part.stl')")
    layer = ms.current_mesh()
    name = f"layer {ms.current_mesh_id()} ({layer.label()!r})"
    if layer.face_number() == 0:
        raise InputError(f"{name} is a point cloud without faces, so it has no inside — make the current layer "
                         "a closed triangle mesh of the part (ms.set_current_mesh(id)), or reconstruct a surface "
                         "first, e.g. ms.generate_surface_reconstruction_screened_poisson()")
    if not layer.is_compact():
        raise InputError(f"{name} has deleted vertices or faces still in memory — compact it first with "
                         "ms.current_mesh().compact()")
    return layer.transformed_vertex_matrix().astype(np.float64), layer.face_matrix().astype(np.int64)


def _check_part_is_the_layer(part_mesh, vertices, faces, source: str) -> None:
    """Raise unless ``part_mesh`` spans the layer's box, to a millionth of its size (float32 rounding passes)."""
    from varoffset_core import InputError

    def box(points, triangles):
        used = np.asarray(points, dtype=np.float64)[np.unique(np.asarray(triangles))]
        return np.array([used.min(axis=0), used.max(axis=0)])

    given, layer = box(part_mesh.vertices, part_mesh.faces), box(vertices, faces)
    size = float((layer[1] - layer[0]).max())
    if not np.allclose(given, layer, rtol=0.0, atol=1e-6 * max(size, 1e-3)):
        raise InputError(f"the part given for {source} is not that layer's mesh (it spans {given.tolist()} mm, "
                         f"the layer {layer.tolist()}) — give the mesh the layer was made from, or no part")


def _compute_layers(vertices, faces, params, progress, source: str, part_file=None) -> _Layers:
    """Run the core's whole pipeline (its post-processing and checks included); return the layers' arrays."""
    from varoffset_core import pipeline
    from varoffset_core.mesh_files import LoadedMesh
    from varoffset_core.mesh_input import prepare_part

    report(progress, "input", 0.0)
    if part_file is None:
        part = prepare_part(LoadedMesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64)),
                            scale=params.scale, source=source)
    else:
        mesh, units = part_file
        _check_part_is_the_layer(mesh, vertices, faces, source)
        part = prepare_part(mesh, scale=params.scale, units=units, source=source)
    result = pipeline.compute_offset(part, params, progress=progress)
    report(progress, "thickness_map", 0.0)
    thickness = result.thickness_at(vertices * params.scale)
    report(progress, "thickness_map", 1.0)
    medial = None
    slit = np.argwhere(result.fields["medial_axis"])
    if len(slit):
        distance = result.fields["part_sdf"][tuple(slit.T)].astype(np.float64)
        medial = (result.grid.index_to_world(slit), distance)
    return _Layers((result.vertices, result.faces), result.inner, medial, thickness, result.report)


def _add_layers(ms, input_id: int, layers: _Layers, progress=None) -> VariableOffsetRun:
    """Add the result layers and the thickness map; on any failure remove what was added."""
    import pymeshlab

    added = []
    report(progress, "layers", 0.0)

    def add(mesh, name):
        ms.add_mesh(mesh, name, set_as_current=True)
        added.append(ms.current_mesh_id())
        return added[-1]

    try:
        offset_id = add(pymeshlab.Mesh(np.asarray(layers.offset[0], np.float64),
                                       np.asarray(layers.offset[1], np.int32)), LAYER_OFFSET)
        inner_id = medial_id = None
        if layers.inner is not None:
            inner_id = add(pymeshlab.Mesh(np.asarray(layers.inner[0], np.float64),
                                          np.asarray(layers.inner[1], np.int32)), LAYER_INNER)
        if layers.medial is not None:
            points, distance = layers.medial
            color = np.tile(np.asarray(MEDIAL_COLOR, np.float64), (len(points), 1))
            medial_id = add(pymeshlab.Mesh(points, v_scalar_array=distance, v_color_matrix=color), LAYER_MEDIAL)
        ms.set_current_mesh(input_id)
        thickness = np.asarray(layers.thickness, dtype=np.float64)
        finite = thickness[np.isfinite(thickness)]
        low, high = (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 1.0)
        attribute = f"{THICKNESS_ATTRIBUTE}_{offset_id}"
        ms.current_mesh().add_vertex_custom_scalar_attribute(thickness, attribute)
        ms.compute_scalar_by_function_per_vertex(q=attribute)
        ms.compute_color_from_scalar_per_vertex(minval=low, maxval=high, colormap=THICKNESS_COLORMAP)
        ms.set_current_mesh(offset_id)
        report(progress, "layers", 1.0)
    except BaseException:
        for layer_id in reversed(added):
            ms.set_current_mesh(layer_id)
            ms.delete_current_mesh()
        ms.set_current_mesh(input_id)
        raise
    return VariableOffsetRun(offset_id, inner_id, medial_id, input_id, layers.report)


def run_variable_offset(ms, params=None, progress=None, source: str | None = None,
                        part=None) -> VariableOffsetRun:
    """The filter, returning every new layer id and the report.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
        Its current layer is the part: a triangle mesh in mm (before ``params.scale``).
    params : varoffset_core.OffsetParams, optional
        As for ``compute_offset``: ``postprocess=True`` (the default) means the core's
        decimation, smoothing and checks; False gives the raw marching cubes mesh.
    progress : callable, optional
        ``progress(stage, fraction)``, for the core's stages and ``MESHLAB_STAGES``; raising
        from it cancels the run (the set is left as it was).
    source : str, optional
        The part's name in messages and in the report's ``input.source`` (the script gives its
        file); default: the layer's id and label.
    part : (varoffset_core.mesh_files.LoadedMesh, str), optional
        The current layer's mesh as ``varoffset_core.mesh_input.load_part_file`` read it from
        its file (mesh, units), to offset instead of the layer's coordinates: pymeshlab's STL
        reader rounds an ASCII STL's coordinates to float32 (the layer itself holds float64),
        while the command line reads them in full, and the core's medial-axis cut can tell
        them apart. It must be the layer's mesh (its box is checked; the script makes the
        layer from it); the thickness map is taken at the layer's vertices.

    Returns
    -------
    VariableOffsetRun

    Raises
    ------
    varoffset_core.InputError (a ValueError)
        No mesh, a point cloud, a non-compact layer, an input the core refuses, a ``part`` that
        is not the layer's mesh.
    varoffset_core.GeometryCheckError
        The offset failed the core's final checks (not closed, crossing itself, the part not inside).
    varoffset_core.MemoryBudgetError
    """
    from varoffset_core import OffsetParams

    params = params if params is not None else OffsetParams()
    vertices, faces = _input_arrays(ms)
    input_id = ms.current_mesh_id()
    source = source if source is not None else f"layer {input_id} ({ms.current_mesh().label()!r})"
    layers = _compute_layers(vertices, faces, params, progress, source, part)
    return _add_layers(ms, input_id, layers, progress)


def apply_variable_offset(ms, progress=None, **params) -> int:
    """Variable offset of the current layer, as a MeshLab filter: adds layers, returns the new current one.

    Parameters
    ----------
    ms : pymeshlab.MeshSet
        Its current layer is the part: a triangle mesh in mm (see ``scale``); open or broken
        meshes are taken as by the core (with a warning).
    progress : callable, optional
        ``progress(stage, fraction)``; raising from it cancels the run.
    **params
        Any field of ``varoffset_core.OffsetParams`` with the same meaning and
        default (``resolution=256``, ``radius_map="paper"``, ``target_faces=30000``,
        ``inner_offset=None``, ...).

    Returns
    -------
    int
        Id of the new layer ``variable_offset``, which is left current.

    Raises
    ------
    ValueError
        An empty set, a point cloud, an unknown parameter or a bad value (the
        message says what to do); the set is left as it was.
    varoffset_core.GeometryCheckError, varoffset_core.MemoryBudgetError
        Also leaving the set as it was.

    Examples
    --------
    >>> import pymeshlab
    >>> ms = pymeshlab.MeshSet()
    >>> ms.load_new_mesh("part.stl")                               # doctest: +SKIP
    >>> offset_id = apply_variable_offset(ms, resolution=128)      # doctest: +SKIP
    >>> ms.current_mesh().label()                                  # doctest: +SKIP
    'variable_offset'
    """
    from varoffset_core import OffsetParams

    options = OffsetParams.from_mapping(params)
    return run_variable_offset(ms, options, progress).offset_id
