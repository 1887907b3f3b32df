"""Write the two mesh files the object sets in envs/ name (metres, standing on z = 0, watertight).

Run:  python scripts/make_env_meshes.py
"""

from pathlib import Path

import numpy as np
import trimesh

OUT = Path(__file__).resolve().parents[1] / "envs" / "meshes"


def main() -> None:
    OUT.mkdir(parents=True, exist_ok=True)
    hexp = trimesh.creation.cylinder(radius=0.038, height=0.12, sections=6)  # hexagonal prism
    hexp.apply_translation([0.0, 0.0, 0.06])
    frustum = trimesh.creation.revolve(np.array([[0.0, 0.0], [0.045, 0.0], [0.028, 0.13], [0.0, 0.13]]), sections=48)
    for name, m in (("hex_prism.stl", hexp), ("frustum.stl", frustum)):
        assert m.is_watertight and m.volume > 0
        m.export(OUT / name)
        print(f"{OUT / name}: {len(m.faces)} faces, extent {np.round(m.extents, 3)} m")


if __name__ == "__main__":
    main()
