"""Tests that run inside FreeCAD: ``freecadcmd -t freecad_workbench.tests.test_app`` (headless) and
``gui_check.py`` (the GUI, under xvfb-run). ``tests/test_freecad_workbench.py`` runs both from pytest."""
