"""The workbench's face in the FreeCAD GUI: task panel width, icons, display, property view, worker dialogs.

Run under a virtual X server at 1280 x 1024 (``tests/test_freecad_gui.py`` does)::

    QTWEBENGINE_DISABLE_SANDBOX=1 FREECAD_USER_HOME=$(mktemp -d) VAROFFSET_GUI_RESULT=panel.json \\
        VAROFFSET_GUI_PICTURES=pictures/ xvfb-run -a -s '-screen 0 1280x1024x24' freecad \\
        freecad_workbench/tests/gui_panel.py

(``FREECAD_USER_HOME`` needs ``Mod/varoffset`` linked to the repository.) One
FreeCAD session checks everything, so the test pays FreeCAD's start once: the
task panel in the Combo View (its minimum width, every widget and the dialog's
buttons inside the visible area), each command's icon, the offset's display
(shaded, translucent, no edge lines), the property view's texts for unset
values, and the worker commands' wiring. The facts go to
``$VAROFFSET_GUI_RESULT`` as JSON; with ``$VAROFFSET_GUI_PICTURES`` the screen
is also saved (``import -window root``, cropped) as ``freecad_panel.png``,
``freecad_result.png`` and ``freecad_properties.png`` (and ``control_flat_lines.png``, the
result drawn with edge lines, which shows that the test's check for them can fail). FreeCAD is left with
``os._exit`` (exit code 0 when every step ran).
"""

import json
import os
import subprocess
import sys
import tempfile
import time
import traceback

import FreeCAD
import FreeCADGui

SCREEN = (1280, 1024)
PROPERTY_PICTURE_WIDTH = 380
PROPERTY_VIEW_WAIT_S = 10.0
"""How long the property view may take to show the selected feature's rows (s)."""
PANEL_PICTURE_HEIGHT = 760
CONTROL_PICTURE = "control_flat_lines.png"
"""Combo View width (px) for the property view's picture."""
RESOLUTION = 64
TARGET_FACES = 2000
VIEW_ROTATION = (0.62, 0.15, 0.15, 0.755)
"""Camera quaternion: mostly along the ribs (y), a little from above, so the slits between them show."""


def _settle(rounds: int = 20) -> None:
    from PySide import QtGui

    for _ in range(rounds):
        QtGui.QApplication.processEvents()
        FreeCADGui.updateGui()


def _combo_view():
    from PySide import QtGui

    window = FreeCADGui.getMainWindow()
    docks = [d for d in window.findChildren(QtGui.QDockWidget) if d.isVisible() and d.objectName() == "Combo View"]
    return docks[0] if docks else None


def _inside(widget, area) -> bool:
    """True when ``widget`` lies wholly inside ``area``'s visible rectangle (both visible)."""
    from PySide import QtCore

    if not widget.isVisible():
        return False
    corner = widget.mapTo(area, QtCore.QPoint(0, 0))
    return corner.x() >= 0 and corner.x() + widget.width() <= area.width()


def _panel_facts(panel) -> dict:
    """The panel's minimum width, and which of its widgets (and the dialog's buttons) are not fully visible."""
    from PySide import QtGui

    form = panel.form
    scroll = form
    while scroll is not None and not isinstance(scroll, QtGui.QScrollArea):
        scroll = scroll.parentWidget()
    viewport = scroll.viewport() if scroll is not None else form.parentWidget()
    layout = form.layout()
    widgets = {}
    for name in ("names", "resolution", "radius_map", "min_offset", "max_offset", "medial_axis",
                 "medial_min_distance", "target_faces", "inner_offset", "combine", "worker"):
        field = getattr(panel, name)
        widgets[name] = field
        label = layout.labelForField(field)
        if label is not None:
            widgets[f"{name} label"] = label
    combo = _combo_view()
    buttons = {}
    for box in combo.findChildren(QtGui.QDialogButtonBox) if combo else []:
        for button in box.buttons():
            if button.isVisible():
                buttons[button.text().replace("&", "")] = button
    return {"minimum_width": form.minimumSizeHint().width(), "combo_view_width": combo.width() if combo else None,
            "viewport_width": viewport.width(), "horizontal_scroll": scroll.horizontalScrollBar().maximum()
            if scroll is not None else None,
            "clipped": sorted(n for n, w in widgets.items() if not _inside(w, viewport)),
            "buttons": sorted(buttons),
            "clipped_buttons": sorted(n for n, b in buttons.items() if not _inside(b, combo)),
            "worker_text": panel.worker.text(), "worker_tooltip": panel.worker.toolTip()}


def _icon_facts() -> dict:
    from PySide import QtGui

    from freecad_workbench import commands

    facts = {}
    for name in commands.MENU:
        try:
            path = FreeCADGui.Command.get(name).getInfo()["pixmap"]
        except (AttributeError, KeyError):  # FreeCADGui.Command.getInfo is missing from some 0.20 builds
            path = None
        pixmap = commands.COMMAND_ICONS[name]
        sizes = [not QtGui.QIcon(pixmap).pixmap(s, s).isNull() for s in (16, 32)]
        facts[name] = {"file": os.path.basename(pixmap), "registered": path, "renders": all(sizes)}
    return facts


def _screen(path: str, crop=None) -> None:
    """Save the X screen (``import -window root``), cropped to ``crop`` = (x, y, w, h) in screen pixels."""
    from PySide import QtGui

    whole = path + ".whole.png"
    subprocess.run(["import", "-window", "root", whole], check=True, timeout=60)
    image = QtGui.QImage(whole)
    if crop is not None:
        image = image.copy(*crop)
    image.save(path)
    os.remove(whole)


def _widget_rect(widget) -> tuple:
    from PySide import QtCore

    corner = widget.mapToGlobal(QtCore.QPoint(0, 0))
    return corner.x(), corner.y(), widget.width(), widget.height()


def _property_rows(tree) -> dict:
    """``{name: value}`` as the property view shows them (display texts of its two columns)."""
    model, rows = tree.model(), {}

    def walk(parent):
        for row in range(model.rowCount(parent)):
            name, value = model.index(row, 0, parent), model.index(row, 1, parent)
            rows[str(model.data(name))] = str(model.data(value))
            walk(name)

    walk(tree.rootIndex())
    return rows


def _property_view():
    from PySide import QtGui

    combo = _combo_view()
    tabs = combo.findChildren(QtGui.QTabWidget)[0]
    tabs.setCurrentIndex(0)
    _settle()
    # why: the property editor is a QTreeView of two columns; the model tree beside it is a QTreeWidget
    trees = [t for t in combo.findChildren(QtGui.QTreeView) if t.isVisible() and not isinstance(t, QtGui.QTreeWidget)
             and t.model() is not None and t.model().columnCount() == 2]
    return trees[-1] if trees else None


def _worker_commands(result: dict) -> None:
    """The worker dialog's start folder and filter; the set-up command calls ``worker_setup.offer_setup``."""
    import types

    from PySide import QtGui

    import freecad_workbench
    from freecad_workbench import commands

    asked = []
    original = QtGui.QFileDialog.getOpenFileName
    QtGui.QFileDialog.getOpenFileName = staticmethod(lambda *args: (asked.append(list(args[1:])), ("", ""))[1])
    try:
        FreeCADGui.runCommand(commands.WORKER_COMMAND)
    finally:
        QtGui.QFileDialog.getOpenFileName = original
    result["worker_dialog"] = {"asked": asked, "expected_folder": commands.worker_dialog_folder()}
    calls = []
    fake = types.ModuleType("freecad_workbench.worker_setup")
    fake.offer_setup = lambda parent=None: calls.append(parent is FreeCADGui.getMainWindow())
    saved = sys.modules.get(fake.__name__), getattr(freecad_workbench, "worker_setup", None)
    sys.modules[fake.__name__] = fake
    freecad_workbench.worker_setup = fake
    try:
        FreeCADGui.runCommand(commands.SETUP_COMMAND)
    finally:
        if saved[0] is None:
            sys.modules.pop(fake.__name__, None)
            del freecad_workbench.worker_setup
        else:
            sys.modules[fake.__name__], freecad_workbench.worker_setup = saved
    result["setup_calls"] = calls


def _release_styles(result: dict) -> None:
    """A 0.1.0 document opens with its offset's objects drawn shaded and translucent (its meshes were opaque)."""
    import shutil

    from freecad_workbench.tests.test_app import RELEASE_DOCUMENT

    folder = tempfile.mkdtemp(prefix="varoffset-gui-")
    try:
        doc = FreeCAD.openDocument(shutil.copy(RELEASE_DOCUMENT, os.path.join(folder, "release.FCStd")))
        result["release_styles"] = {
            name: [doc.getObject(name).ViewObject.DisplayMode, doc.getObject(name).ViewObject.Transparency]
            for name in ("Part_VariableOffset", "Part_VariableOffsetMesh", "Part_InnerOffsetMesh")}
        FreeCAD.closeDocument(doc.Name)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _check(result: dict) -> None:
    from freecad_workbench.tests.test_app import make_rib_section

    window = FreeCADGui.getMainWindow()
    window.setGeometry(0, 0, *SCREEN)
    window.showMaximized()
    FreeCADGui.activateWorkbench("VarOffsetWorkbench")
    from freecad_workbench import commands

    commands.MESSAGE_BOXES = False
    _settle()
    result["window"] = [window.width(), window.height()]
    result["commands"] = [c for c in commands.MENU if c in FreeCADGui.listCommands()]
    result["icons"] = _icon_facts()
    _worker_commands(result)
    _release_styles(result)
    pictures = os.environ.get("VAROFFSET_GUI_PICTURES")
    doc = FreeCAD.newDocument("Ribs")
    part, _gaps = make_rib_section(doc)
    part.ViewObject.ShapeColor = (0.95, 0.55, 0.15)
    view = FreeCADGui.ActiveDocument.ActiveView
    view.setAnimationEnabled(False)  # why: an animated turn would end after the fitAll below and undo it
    view.setCameraOrientation(VIEW_ROTATION)
    _settle()
    view.fitAll()
    FreeCADGui.Selection.clearSelection()
    FreeCADGui.Selection.addSelection(part)
    FreeCADGui.runCommand(commands.OFFSET_COMMAND)
    panel = commands.OffsetCommand.panel
    FreeCADGui.Selection.clearSelection()
    _settle()
    view.fitAll()
    _settle()
    result["panel"] = _panel_facts(panel)
    if pictures:
        x, y, w, h = _widget_rect(_combo_view())
        _screen(os.path.join(pictures, "freecad_panel.png"), (x, y, SCREEN[0] - x, min(h, PANEL_PICTURE_HEIGHT)))
    panel.resolution.setValue(RESOLUTION)
    panel.target_faces.setValue(TARGET_FACES)
    panel.accept()
    feature, mesh = panel.added[0], panel.added[1]
    FreeCADGui.Selection.clearSelection()
    view.fitAll()
    _settle()
    result["display"] = {"solid": [feature.ViewObject.Visibility, feature.ViewObject.DisplayMode,
                                   feature.ViewObject.Transparency, feature.SolidStatus],
                         "mesh": [mesh.ViewObject.Visibility, mesh.ViewObject.DisplayMode,
                                  mesh.ViewObject.Transparency],
                         "faces": len(feature.Shape.Faces)}
    if pictures:
        x, y, w, h = _widget_rect(window.centralWidget())
        _screen(os.path.join(pictures, "freecad_result.png"), (x, y, w, h))
        # the control for the test's edge-line check: the same view in FreeCAD's default "Flat Lines"
        feature.ViewObject.DisplayMode = "Flat Lines"
        _settle()
        _screen(os.path.join(pictures, CONTROL_PICTURE), (x, y, w, h))
        feature.ViewObject.DisplayMode = "Shaded"
        _settle()
    FreeCADGui.Selection.addSelection(feature)
    if pictures:  # why: wide enough for the property names, for the picture only (the panel was checked at 264 px)
        from PySide import QtCore

        window.resizeDocks([_combo_view()], [PROPERTY_PICTURE_WIDTH], QtCore.Qt.Horizontal)
    tree = _property_view()
    if pictures and tree is not None:
        tree.header().resizeSection(0, PROPERTY_PICTURE_WIDTH // 2)
        _settle()
    rows = _property_rows(tree) if tree is not None else {}
    # why: the property editor fills its model from the selection on a later event round, which a loaded
    # machine can delay past one _settle; wait for the feature's rows rather than read an empty view
    deadline = time.monotonic() + PROPERTY_VIEW_WAIT_S
    while tree is not None and "Voxel Size" not in rows and time.monotonic() < deadline:
        _settle()
        time.sleep(0.05)
        rows = _property_rows(tree)
    result["property_view"] = {name: rows.get(name) for name in ("Voxel Size", "Max Memory Gb", "Min Offset",
                                                                 "Max Offset", "Max Error", "Inner Offset",
                                                                 "Linear Deflection", "Resolution")}
    if pictures and tree is not None:
        x, y, w, h = _widget_rect(tree)
        _screen(os.path.join(pictures, "freecad_properties.png"), (x, y, w, h))


def main() -> int:
    result = {"ok": False}
    try:
        _check(result)
        result["ok"] = True
    except Exception:  # every failure goes into the result file, then FreeCAD exits
        result["error"] = traceback.format_exc()
    path = os.environ.get("VAROFFSET_GUI_RESULT") or os.path.join(tempfile.gettempdir(), "varoffset_panel.json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(result, fh, indent=1)
    return 0 if result["ok"] else 1


os._exit(main())
