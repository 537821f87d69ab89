<?xml version="1.0" encoding="UTF-8" standalone="no" ?>
<package format="1" xmlns="https://wiki.freecad.org/Package_Metadata">
  <name>VarOffset</name>
  <description>Variable offset computation space around injection-molded parts: an offset solid whose distance follows the local wall thickness, cut by thin slits along the outer medial axis, for cooling channel design and Comsol export.</description>
  <version>0.1.0</version>
  <date>2026-12-13</date>
  <maintainer email="maintainers@users.noreply.varoffset.example">varoffset maintainers</maintainer>
  <license>MIT</license>
  <icon>freecad_workbench/resources/varoffset.svg</icon>
  <freecadmin>0.20.0</freecadmin>
  <content>
    <workbench>
      <name>VarOffset</name>
      <classname>VarOffsetWorkbench</classname>
      <subdirectory>./</subdirectory>
      <icon>freecad_workbench/resources/varoffset.svg</icon>
    </workbench>
  </content>
</package>
