# varoffset: FreeCAD runs this file at start-up, in the GUI and in freecadcmd alike.
# It only registers the workbench's tests (run them with: freecadcmd -t freecad_workbench.tests.test_app).
import FreeCAD

FreeCAD.__unit_test__ += ["freecad_workbench.tests.test_app"]
