"""Write the reactive grasp controller's demonstration, ``tasks/assets/grasp_demo.csv``.

The paper's demonstration was one VICON recording of a human grasp (Kroemer et al. 2010, Sec. 3.2);
ours is synthetic, :func:`tasks.grasp_task.synthetic_demonstration` (its docstring says what it
is). Run once; the file is committed, so the controller does not depend on this script.

Usage: python scripts/make_grasp_demo.py [--out PATH]
"""

from __future__ import annotations

import argparse

import numpy as np

from tasks import grasp_task


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=str(grasp_task.DEMO_PATH))
    args = parser.parse_args(argv)
    demo = grasp_task.synthetic_demonstration()
    header = (
        f"x_p,y_p,z_p,flex1,flex2,flex3  # synthetic human-like grasp, dt={grasp_task.DEMO_DT} s, "
        f"tau={grasp_task.DEMO_TAU} s (tasks/grasp_task.py)"
    )
    np.savetxt(args.out, demo, delimiter=",", fmt="%.8f", header=header, comments="")
    print(f"wrote {args.out}: {demo.shape[0]} samples")


if __name__ == "__main__":
    main()
