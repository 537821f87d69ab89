# varoffset: FreeCAD runs this file at GUI start-up with exec(), so imports go inside the methods.


class VarOffsetWorkbench(Workbench):  # noqa: F821 (FreeCAD provides Workbench)
    """Variable offset computation space around molded parts, cut along the outer medial axis."""

    MenuText = "VarOffset"
    ToolTip = "Variable offset solid around a molded part, following its wall thickness (for cooling design)"

    def __init__(self):
        import os

        import freecad_workbench

        self.__class__.Icon = os.path.join(os.path.dirname(freecad_workbench.__file__), "resources", "varoffset.svg")

    def Initialize(self):
        from freecad_workbench import commands

        self.appendToolbar("VarOffset", list(commands.TOOLBAR))
        self.appendMenu("&VarOffset", list(commands.MENU))

    def GetClassName(self):
        return "Gui::PythonWorkbench"


FreeCADGui.addWorkbench(VarOffsetWorkbench())  # noqa: F821 (FreeCAD provides FreeCADGui)
