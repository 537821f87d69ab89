"""Write the bundled example parts (build123d), in millimetres.

    .venv/bin/python examples/make_examples.py

``u_shape.stl``: the paper's U-shape (Section 4.1), 60 mm between the flanks,
50 mm high and deep, 2 mm walls, 28 triangles. ``rib_section.stl``: a section
of ribbed box (the paper's Figure 6): three 2 mm ribs, 20 mm high, 6 and 8 mm
apart, on a 2 mm plate.
"""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tests.fixtures import rib_section, u_shape  # noqa: E402

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    u_shape(2.0)[0].export(HERE / "u_shape.stl")
    rib_section()[0].export(HERE / "rib_section.stl")
    print("wrote", HERE / "u_shape.stl", HERE / "rib_section.stl")
