"""Regenerate ``tasks/assets/*.xml``: the MJX mirrors of the analytic tasks' default parameters
and the HOAP-2 stand-in humanoid (:mod:`tasks.hoap2`).

Usage: python scripts/make_mjcf_assets.py   (the tests fail when an asset is out of date)
"""

from pathlib import Path

from tasks import hoap2, mjx_tasks, registry

if __name__ == "__main__":
    analytic = {name: registry.entry(name) for name in registry.names() if not name.endswith("-mjx")}
    for path in mjx_tasks.write_assets(analytic):
        print("wrote", path)
    path = Path(hoap2.__file__).parent / "assets" / "hoap2.xml"
    path.write_text(hoap2.xml())
    print("wrote", path)
