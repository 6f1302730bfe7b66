"""Make the excerpts in this folder from the two BROAD trials (run once, by hand; see README.md):
``python tests/data/broad/make_excerpt.py PATH/TO/broad``."""

import sys
from pathlib import Path

import numpy as np
import scipy.io

TRIALS = ("03_undisturbed_slow_rotation_C", "10_undisturbed_slow_translation_A")


def main(src: str) -> None:
    for name in TRIALS:
        d = scipy.io.loadmat(str(Path(src) / f"{name}.mat"), squeeze_me=True)
        rest = int(np.flatnonzero(np.asarray(d["movement"]) > 0)[0])  # the first moving sample
        np.savez_compressed(
            Path(__file__).with_name(f"{name}_rest.npz"),
            imu_gyr=np.asarray(d["imu_gyr"][:rest], dtype=np.float32),
            imu_acc=np.asarray(d["imu_acc"][:rest], dtype=np.float32),
            opt_quat=np.asarray(d["opt_quat"][:rest], dtype=np.float64),
            sampling_rate=float(d["sampling_rate"]),
        )
        print(name, rest, "samples at rest")


if __name__ == "__main__":
    main(sys.argv[1])
