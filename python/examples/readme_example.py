"""The README's Python example: fit a game-engine rig to an animation held in numpy, check it, and save it."""
import numpy as np

import hyperskin

# An animation as arrays: a bar of 200 points whose right half turns about the z axis over 10 frames. Any
# (frames, vertices, 3) array will do, or hyperskin.read_animation("walk.fbx") for a file.
x = np.linspace(-1.0, 1.0, 200)
rest = np.stack([x, 0.1 * np.sin(7 * x), 0.1 * np.cos(5 * x)], axis=1)
poses = []
for p in range(10):
    angle = 0.1 * p * (x > 0)
    c, s = np.cos(angle), np.sin(angle)
    poses.append(np.stack([c * rest[:, 0] - s * rest[:, 1], s * rest[:, 0] + c * rest[:, 1], rest[:, 2]], axis=1))
poses = np.array(poses)

rig = hyperskin.fit(rest, poses, handles=2, rigid=True, max_influences=2)  # the options of `hyperskin fit --help`
print("E_RMS %.3g, weights %s, transforms %s" % (rig.report["metrics"]["e_rms"], rig.weights.shape,
                                                 rig.transforms.shape))
assert np.abs(hyperskin.skin(rig, rest) - poses).max() < 1e-3
hyperskin.write_rig("example_rig", rig)  # weights.npy, transforms.npy, skin.txt, report.json
