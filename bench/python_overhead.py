"""The Python module's overhead over the C++ fit: hyperskin.fit's wall time against the library's fit() alone (which
the module times inside and reports as report["seconds"]["total"]), in one process, median of REPEAT runs.

    PYTHONPATH=build/python /usr/bin/python3 bench/python_overhead.py REST.obj POSES_DIR HANDLES [REPEAT]
"""
import statistics
import sys
import time

import hyperskin

rest_file, poses_dir, handles = sys.argv[1], sys.argv[2], int(sys.argv[3])
repeat = int(sys.argv[4]) if len(sys.argv) > 4 else 3
rest, poses, faces, _ = hyperskin.read_animation(poses_dir, rest=rest_file)
wall, inner = [], []
for _ in range(repeat):
    started = time.perf_counter()
    rig = hyperskin.fit(rest, poses, faces, handles=handles, threads=2)
    wall.append(time.perf_counter() - started)
    inner.append(rig.report["seconds"]["total"])
w, c = statistics.median(wall), statistics.median(inner)
print("hyperskin.fit %.3f s, the C++ fit inside it %.3f s: overhead %.2f %% (median of %d, E_RMS %.4g)" %
      (w, c, 100 * (w - c) / c, repeat, rig.report["metrics"]["e_rms"]))
