"""Tests of the Python module (python/hyperskin), run by CTest with Debian's /usr/bin/python3 and PYTHONPATH set to
the build's python/ folder. HYPERSKIN_CLI names the CLI that the module must agree with."""
import _thread
import json
import os
import resource
import subprocess
import threading
import time

import numpy as np
import pytest

import hyperskin

CLI = os.environ.get("HYPERSKIN_CLI", "")


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    """The CLI's built-in example (a tube bent by 3 bones, 5 poses) as OBJ files, and its arrays."""
    if not CLI:
        pytest.skip("HYPERSKIN_CLI is not set")
    d = tmp_path_factory.mktemp("example")
    subprocess.run([CLI, "example", "-q", str(d / "anim"), "--bones", "3", "--poses", "5"], check=True)
    rest, poses, faces, info = hyperskin.read_animation(d / "anim/poses", rest=str(d / "anim/rest.obj"))
    return d, rest, poses, faces


def test_the_same_rig_as_the_cli(example, tmp_path):
    d, rest, poses, faces = example
    options = dict(rigid=True, max_influences=2, smooth=2.5, refine_iters=20)
    subprocess.run([CLI, "fit", "-q", "--rest", str(d / "anim/rest.obj"), str(d / "anim/poses"), "-H", "3", "--rigid",
                    "-K", "2", "--smooth", "2.5", "--refine-iters", "20", "-o", str(tmp_path / "cli")], check=True)
    rig = hyperskin.fit(rest, poses, faces, handles=3, **options)
    assert np.array_equal(rig.weights, np.load(tmp_path / "cli/weights.npy"))
    assert np.array_equal(rig.transforms, np.load(tmp_path / "cli/transforms.npy"))
    cli_report = json.loads((tmp_path / "cli/report.json").read_text())
    assert rig.report["parameters"] == cli_report["parameters"]
    assert rig.report["metrics"]["e_rms"] == cli_report["metrics"]["e_rms"]
    # The rig directory the CLI wrote reads back as the same rig.
    back = hyperskin.read_rig(tmp_path / "cli")
    assert np.array_equal(back.weights, rig.weights) and back.report["metrics"] == cli_report["metrics"]


def test_any_float_type_and_memory_order(example):
    _, rest, poses, faces = example
    # Values that float32 holds exactly, so that every form of the input carries the same numbers.
    rest = rest.astype(np.float32).astype(np.float64)
    poses = poses.astype(np.float32).astype(np.float64)
    reference = hyperskin.fit(rest, poses, faces, handles=3)
    for r, p in [(rest.astype(np.float32), poses.astype(np.float32)), (np.asfortranarray(rest), np.asfortranarray(poses)),
                 (rest[:, ::-1][:, ::-1], poses.transpose(1, 0, 2).copy().transpose(1, 0, 2))]:
        rig = hyperskin.fit(r, p, faces.astype(np.int32), handles=3)
        assert np.array_equal(rig.weights, reference.weights)
    assert reference.weights.dtype == np.float64 and reference.weights.flags["C_CONTIGUOUS"]
    assert reference.transforms.shape == (poses.shape[0], 3, 3, 4)


def test_bad_arguments_are_clean_exceptions(example):
    _, rest, poses, faces = example
    cases = [
        (ValueError, "rest must have shape (N, 3), got (1152, 2)", dict(rest=rest[:, :2])),
        (ValueError, "poses must have shape (P, 1152, 3), got (5, 1151, 3)", dict(poses=poses[:, :-1])),
        (ValueError, "NaN", dict(rest=np.where(np.arange(rest.size).reshape(rest.shape) == 7, np.nan, rest))),
        (ValueError, "faces: face", dict(faces=faces + len(rest))),
        (ValueError, "must be an array of numbers", dict(rest="abc")),
        (ValueError, "handles must be at least 1", dict(handles=0)),
        (TypeError, "handles must be an integer", dict(handles=True)),
        (TypeError, "unexpected keyword argument 'rigidity'", dict(rigidity=True)),
        (TypeError, "rigid must be True or False", dict(rigid=1)),
        (TypeError, "smooth must be a number", dict(smooth="a lot")),
        (ValueError, "threads must be in [0, 1024] (got 100000)", dict(threads=100000)),
        (ValueError, "rigid works inside the refinement, which refine_iters 0 turns off", dict(rigid=True, refine_iters=0)),
        (ValueError, "'fast' is unknown", dict(preset="fast")),
        (TypeError, "progress must be callable", dict(progress=3)),
        (ValueError, "more than the", dict(handles=len(rest) + 1)),
    ]
    for error, message, change in cases:
        args = dict(rest=rest, poses=poses, faces=faces, handles=3)
        args.update(change)
        with pytest.raises(error) as info:
            hyperskin.fit(**args)
        assert message in str(info.value), (message, str(info.value))
    with pytest.raises(OSError, match="nope.obj"):
        hyperskin.read_animation("nope.obj")
    with pytest.raises(OSError, match="no such rig"):
        hyperskin.read_rig("/nonexistent/rig")


def test_progress_can_stop_and_its_exceptions_come_back(example):
    _, rest, poses, faces = example
    seen = []

    def record(stage, iteration, e_rms):
        seen.append((stage, iteration, e_rms))

    hyperskin.fit(rest, poses, faces, handles=3, progress=record)
    assert {"vertex_transforms", "closest_flat", "simplex", "refine"} <= {s for s, _, _ in seen}
    stopped = hyperskin.fit(rest, poses, faces, handles=3, progress=lambda s, i, e: s != "closest_flat")
    assert stopped.report["stopped_early"] is True
    assert np.allclose(stopped.weights.sum(axis=1), 1)

    class Boom(Exception):
        pass

    def boom(stage, iteration, e_rms):
        raise Boom("from the callback")

    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for _ in range(30):
        with pytest.raises(Boom, match="from the callback"):
            hyperskin.fit(rest, poses, faces, handles=3, progress=boom)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 50_000  # kB: no leak per call


def test_ctrl_c_stops_the_fit_with_keyboard_interrupt(tmp_path):
    if not CLI:
        pytest.skip("HYPERSKIN_CLI is not set")
    # A fit that takes over a second on 2 threads (1.35 s on the development machine: 14400 vertices, 40 poses, 174
    # passes), interrupted after 0.3 s. (The earlier 3600 vertices and 20 poses took 0.36 s, so the interrupt came
    # after the fit wherever the machine was not loaded.)
    subprocess.run([CLI, "example", "-q", str(tmp_path / "big"), "--bones", "6", "--poses", "40", "--rings", "600"],
                   check=True)
    rest, poses, faces, _ = hyperskin.read_animation(tmp_path / "big/poses", rest=str(tmp_path / "big/rest.obj"))
    timer = threading.Timer(0.3, _thread.interrupt_main)
    started = time.monotonic()
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        hyperskin.fit(rest, poses, faces, handles=6, rigid=True, max_influences=2, refine_iters=100000, refine_tol=0.0,
                      threads=2)
    assert time.monotonic() - started < 30


def test_fit_releases_the_gil(example):
    _, rest, poses, faces = example
    ticks = 0
    done = threading.Event()

    def run():
        hyperskin.fit(rest, poses, faces, handles=3, rigid=True, refine_iters=200, refine_tol=0.0)
        done.set()

    worker = threading.Thread(target=run)
    worker.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    worker.join()
    assert ticks > 10  # this thread ran while the fit did


def test_skin_evaluate_and_the_rig_directory(example, tmp_path):
    _, rest, poses, faces = example
    rig = hyperskin.fit(rest, poses, faces, handles=3, solve_rest=True)
    assert rig.rest is not None and rig.rest.shape == rest.shape
    rebuilt = hyperskin.skin(rig, rest)
    assert rebuilt.shape == poses.shape
    metrics = hyperskin.evaluate(rig, rest, poses)
    e_rms = 1000 * np.linalg.norm(rebuilt - poses) / np.sqrt(poses.size) / (np.linalg.norm(np.ptp(rest, axis=0)) / 2)
    assert metrics["e_rms"] == pytest.approx(e_rms, rel=1e-9)
    assert metrics["e_rms"] == pytest.approx(rig.report["metrics"]["e_rms"], rel=1e-12)
    hyperskin.write_rig(tmp_path / "rig", rig)
    back = hyperskin.read_rig(tmp_path / "rig")
    assert np.array_equal(back.weights, rig.weights) and np.array_equal(back.rest, rig.rest)
    assert back.report == rig.report
    assert sorted(os.listdir(tmp_path / "rig")) == ["report.json", "rest.npy", "skin.txt", "transforms.npy",
                                                     "weights.npy"]
    # A rig made by hand: weights on the simplex, any transforms.
    hand = hyperskin.Rig(np.full((len(rest), 2), 0.5), np.tile(np.eye(3, 4), (poses.shape[0], 2, 1, 1)))
    assert np.allclose(hyperskin.skin(hand, rest), np.broadcast_to(rest, poses.shape))


def test_one_half_of_an_existing_rig_kept(example, tmp_path):
    d, rest, poses, faces = example
    rig = hyperskin.fit(rest, poses, faces, handles=3, rigid=True, max_influences=2)
    # A new clip on the same skin: the transforms of the later poses for the weights of a fit on the earlier ones.
    first = hyperskin.fit(rest, poses[:3], faces, handles=3, rigid=True, max_influences=2)
    later = hyperskin.fit_transforms(rest, poses[3:], first.weights, faces, rigid=True)
    assert np.array_equal(later.weights, first.weights) and later.transforms.shape == (2, 3, 3, 4)
    assert later.report["existing_rig"]["kept"] == "weights"
    assert later.report["metrics"]["e_rms"] < 5 * rig.report["metrics"]["e_rms"] + 0.01
    # The same as the CLI's --weights.
    hyperskin.write_rig(tmp_path / "first", first)
    subprocess.run([CLI, "fit", "-q", "--rest", str(d / "anim/rest.obj"), str(d / "anim/poses"), "--weights",
                    str(tmp_path / "first"), "--rigid", "-o", str(tmp_path / "cli")], check=True)
    everything = hyperskin.fit_transforms(rest, poses, first.weights, faces, rigid=True)
    assert np.array_equal(everything.transforms, np.load(tmp_path / "cli/transforms.npy"))
    # The weights for given transforms, with the influence limit.
    again = hyperskin.fit_weights(rest, poses, rig.transforms, faces, max_influences=2, rigid=True)
    assert np.array_equal(again.transforms, rig.transforms)
    assert (np.count_nonzero(again.weights, axis=1) <= 2).all()
    # Its own weights are one candidate the per-vertex search may miss (it starts from uniform weights), so a bound.
    assert again.report["metrics"]["e_rms"] <= 1.5 * rig.report["metrics"]["e_rms"]
    # What the kept half makes meaningless, and halves that do not fit, are ValueErrors.
    with pytest.raises(ValueError, match="max_influences"):
        hyperskin.fit_transforms(rest, poses, first.weights, faces, max_influences=2)
    with pytest.raises(ValueError, match="weights"):
        hyperskin.fit_transforms(rest, poses, first.weights[:-1], faces)
    with pytest.raises(ValueError, match="12 per pose"):
        hyperskin.fit_weights(rest, poses, rig.transforms[:2], faces)
    # Some handles locked: theirs kept, the others solved with the weights (the CLI's --lock-handles).
    locked = hyperskin.fit_weights(rest, poses, rig.transforms, faces, lock_handles=[1], rigid=True, max_influences=2)
    assert np.array_equal(locked.transforms[:, 1], rig.transforms[:, 1])
    assert locked.report["existing_rig"]["locked_handles"] == [1]
    hyperskin.write_rig(tmp_path / "whole", rig)
    subprocess.run([CLI, "fit", "-q", "--rest", str(d / "anim/rest.obj"), str(d / "anim/poses"), "--transforms",
                    str(tmp_path / "whole"), "--lock-handles", "1", "--rigid", "-K", "2", "-o", str(tmp_path / "cli_t")],
                   check=True)
    assert np.array_equal(locked.transforms, np.load(tmp_path / "cli_t/transforms.npy"))
    with pytest.raises(ValueError, match="locked handle 3"):
        hyperskin.fit_weights(rest, poses, rig.transforms, faces, lock_handles=[3])


def test_a_skeleton_is_the_cli_s_and_survives_the_rig_directory(example, tmp_path):
    d, rest, poses, faces = example
    rig = hyperskin.fit(rest, poses, faces, handles=3, rigid=True, max_influences=2, skeleton=True)
    assert rig.parents.shape == (3,) and rig.joints.shape == (3, 3)
    assert (rig.parents == -1).sum() >= 1 and rig.report["skeleton"]["fixed_bone_lengths"]
    # Every child's joint moves with its parent (fixed bone lengths).
    for j, up in enumerate(rig.parents):
        if up >= 0:
            c = np.append(rig.joints[j], 1.0)
            assert np.abs(rig.transforms[:, j] @ c - rig.transforms[:, up] @ c).max() < 1e-9
    subprocess.run([CLI, "fit", "-q", "--rest", str(d / "anim/rest.obj"), str(d / "anim/poses"), "-H", "3", "--rigid",
                    "-K", "2", "--skeleton", "-o", str(tmp_path / "cli")], check=True)
    cli = hyperskin.read_rig(tmp_path / "cli")
    assert np.array_equal(cli.parents, rig.parents) and np.array_equal(cli.joints, rig.joints)
    assert np.array_equal(cli.transforms, rig.transforms)
    hyperskin.write_rig(tmp_path / "again", rig)
    back = hyperskin.read_rig(tmp_path / "again")
    assert np.array_equal(back.parents, rig.parents) and np.array_equal(back.joints, rig.joints)
    with pytest.raises(ValueError, match="rigid"):
        hyperskin.fit(rest, poses, faces, handles=3, skeleton=True)
    cycle = hyperskin.Rig(rig.weights, rig.transforms, parents=np.array([1, 2, 0]), joints=rig.joints)
    with pytest.raises(ValueError, match="ancestor"):
        hyperskin.write_rig(tmp_path / "bad", cycle)


def test_read_animation_takes_numpy_poses(tmp_path, example):
    _, rest, poses, faces = example
    np.save(tmp_path / "poses.npy", poses.astype(np.float32))
    np.save(tmp_path / "rest.npy", rest)
    np.save(tmp_path / "faces.npy", faces)
    r, p, f, info = hyperskin.read_animation(tmp_path / "poses.npy", rest=str(tmp_path / "rest.npy"),
                                             faces=str(tmp_path / "faces.npy"), fps=30)
    assert np.array_equal(r, rest) and np.array_equal(f, faces)
    assert np.allclose(p, poses, atol=1e-6)
    assert info["frames_per_second"] == 30 and len(info["times"]) == poses.shape[0]


def test_every_option_is_a_keyword_with_its_declared_default():
    import inspect

    parameters = inspect.signature(hyperskin.fit).parameters
    assert len(hyperskin.OPTIONS) == 37
    for name, (section, default, help) in hyperskin.OPTIONS.items():
        assert name in parameters, name
        assert parameters[name].default == default, name
        assert help and name in hyperskin.fit.__doc__
    stub = open(os.path.join(os.path.dirname(hyperskin.__file__), "__init__.pyi")).read()
    for name in hyperskin.OPTIONS:
        assert name + ":" in stub, name


def test_readme_examples_are_the_files_the_suite_runs(tmp_path):
    """The README's Python and Blender examples are these files, verbatim; the Python one runs here (the Blender one
    in CTest's Blender.ReadmeExampleBakesAndExportsFbx)."""
    root = os.path.join(os.path.dirname(__file__), "..", "..")
    readme = open(os.path.join(root, "README.md")).read()
    for path in ("python/examples/readme_example.py", "blender/bake_example.py"):
        assert "```python\n" + open(os.path.join(root, path)).read() + "```" in readme, path
    subprocess.run(["/usr/bin/python3", os.path.join(root, "python/examples/readme_example.py")], check=True,
                   cwd=tmp_path, env=dict(os.environ))
    assert (tmp_path / "example_rig/weights.npy").exists()
