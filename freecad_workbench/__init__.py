"""varoffset in FreeCAD: the variable offset of a part as a parametric feature of the document.

``offset_objects(doc, objects, combine=False, **params)`` is the one GUI-free
job behind the toolbar command, the feature's recompute and the batch command
``varoffset-freecad``; ``export_for_comsol`` writes the part and its offset for
Comsol. The core runs in a worker process in the project's own Python (see
``worker_client``), so this package imports only FreeCAD, the standard library
and numpy. Importing the package itself needs none of them: the batch command
line (``batch_cli``) runs in the project's environment, without FreeCAD.
"""

__all__ = ["offset_objects", "export_for_comsol"]
__version__ = "0.1.0"


def __getattr__(name):
    if name == "offset_objects":
        from .offset import offset_objects

        return offset_objects
    if name == "export_for_comsol":
        from .export import export_for_comsol

        return export_for_comsol
    raise AttributeError(f"module 'freecad_workbench' has no attribute {name!r}")
