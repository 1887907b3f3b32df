"""Regenerate models/sdh/sdh.urdf and models/sdh/sdh.xml from graspmoduli.hands.sdh_model.

Run:  python scripts/make_sdh_model.py
"""

from pathlib import Path

from graspmoduli.hands.sdh_model import mjcf_text, urdf_text

if __name__ == "__main__":
    root = Path(__file__).resolve().parents[1] / "models" / "sdh"
    root.mkdir(parents=True, exist_ok=True)
    (root / "sdh.urdf").write_text(urdf_text())
    (root / "sdh.xml").write_text(mjcf_text())
    print(f"wrote {root / 'sdh.urdf'} and {root / 'sdh.xml'}")
