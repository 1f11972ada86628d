"""OpenCV FileStorage calibrations and every import form of `fringecast import-calibration`,
against the CLI on the same files: the same calibration, exactly (identical arrays)."""

from pathlib import Path
from typing import Any, Dict, List

import numpy as np
import pytest

import fringecast as fc
from conftest import run_cli

pytestmark = pytest.mark.skipif(not fc.HAS_OPENCV, reason="built without the calibration feature")

SIZES = ["--camera-size", "640x480", "--projector-size", "1140x912"]
SIZE_KW: Dict[str, Any] = dict(camera_size=(640, 480), projector_size=(1140, 912))


@pytest.fixture(scope="module")
def rig(capture: Path) -> fc.Calibration:
    return fc.Calibration.load(capture / "rig.json")


def cli_import(tmp: Path, name: str, *args: str) -> fc.Calibration:
    out = tmp / f"{name}.json"
    run_cli("import-calibration", *args, "--out", str(out))
    return fc.Calibration.load(out)


def savetxt(path: Path, a: "np.ndarray[Any, Any]") -> Path:
    np.savetxt(path, np.atleast_2d(a), fmt="%.17g")
    return path


def close(a: fc.Calibration, b: fc.Calibration) -> None:
    """The same calibration up to rounding (imports recompose the pose)."""
    for name in ("camera_matrix", "projector_matrix", "camera_distortion",
                 "projector_distortion", "rotation", "translation"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-12, atol=1e-12)
    assert (a.camera_size, a.projector_size) == (b.camera_size, b.projector_size)


def test_opencv_yaml_save_load_and_the_cli_agree(tmp_path: Path, rig: fc.Calibration) -> None:
    yml = tmp_path / "rig.yml"
    rig.save(yml)
    text = yml.read_text()
    assert text.startswith("%YAML:1.0") and "K1: !!opencv-matrix" in text
    assert rig.to_opencv_yaml() == text
    # read back exactly, by the package and by the CLI
    assert fc.Calibration.load(yml) == rig
    assert fc.Calibration.from_opencv_yaml(text) == rig
    want = cli_import(tmp_path, "c", "--opencv", str(yml))
    assert fc.Calibration.import_opencv(yml) == want
    close(want, rig)
    # a capture's calibration may be a YAML file too
    with pytest.raises(fc.InvalidInputError, match="not written"):
        rig.save(tmp_path / "rig.xml")


def test_opencv_import_with_key_mappings_sizes_and_conventions(
    tmp_path: Path, rig: fc.Calibration
) -> None:
    renames = {"K1:": "M1:", "K2:": "M4:", "D2:": "D4:", "R:": "Rlp:", "T:": "Tlp:"}
    lines: List[str] = []
    for line in rig.to_opencv_yaml().splitlines():
        if line.split(":")[0] in ("camera_width", "camera_height", "projector_width",
                                  "projector_height"):
            continue
        for a, b in renames.items():
            if line.startswith(a):
                line = b + line[len(a):]
        lines.append(line)
    other = tmp_path / "other.yml"
    other.write_text("\n".join(lines) + "\n")
    keys = {"projector_matrix": "M4", "projector_distortion": "D4", "rotation": "Rlp",
            "translation": "Tlp"}
    keys_arg = ",".join(f"{k}={v}" for k, v in keys.items())
    want = cli_import(tmp_path, "k", "--opencv", str(other), "--keys", keys_arg, *SIZES)
    close(want, rig)
    assert fc.Calibration.load(other, keys=keys, **SIZE_KW) == rig
    assert fc.Calibration.import_opencv(other, keys=keys, **SIZE_KW) == want
    # without the mapping every missing key is named
    with pytest.raises(fc.InvalidInputError, match="projector_matrix") as e:
        fc.Calibration.load(other, **SIZE_KW)
    assert "rotation" in str(e.value) and "translation" in str(e.value)
    with pytest.raises(fc.InvalidInputError, match="unknown role"):
        fc.Calibration.load(other, keys={"projector": "M4"})
    # the pose read the other way, in metres, with a depth range: as the CLI does it
    yml = tmp_path / "rig.yml"
    rig.save(yml)
    args = ["--convention", "projector-to-camera", "--unit-mm", "1000", "--z-min", "600",
            "--z-max", "950"]
    want = cli_import(tmp_path, "m", "--opencv", str(yml), *args)
    got = fc.Calibration.import_opencv(yml, convention="projector-to-camera", unit_mm=1000.0,
                                       depth_range=(600.0, 950.0))
    assert got == want and got != rig and got.depth_range == (600.0, 950.0)


def test_text_matrix_imports_match_the_cli(tmp_path: Path, rig: fc.Calibration) -> None:
    d = tmp_path
    kc, kp = rig.camera_matrix, rig.projector_matrix
    dc, dp = rig.camera_distortion, rig.projector_distortion
    r, t = rig.rotation, rig.translation
    files = {
        "Kc": savetxt(d / "Kc.txt", kc), "Kp": savetxt(d / "Kp.txt", kp),
        "Dc": savetxt(d / "Dc.txt", dc), "Dp": savetxt(d / "Dp.txt", dp),
        "R": savetxt(d / "R.txt", r), "T": savetxt(d / "T.txt", t),
        "pose": savetxt(d / "pose.txt", np.hstack([r, t[:, None]])),
    }
    intr = ["--camera-matrix", str(files["Kc"]), "--camera-dist", str(files["Dc"]),
            "--projector-matrix", str(files["Kp"]), "--projector-dist", str(files["Dp"])]
    # rotation + translation: the files, and the same numbers as arrays
    want = cli_import(d, "rt", *intr, "--rotation", str(files["R"]), "--translation",
                      str(files["T"]), *SIZES)
    close(want, rig)
    by_path = fc.Calibration.import_matrices(
        files["Kc"], files["Kp"], camera_distortion=files["Dc"],
        projector_distortion=files["Dp"], rotation=files["R"], translation=files["T"], **SIZE_KW)
    by_array = fc.Calibration.import_matrices(
        kc, kp, camera_distortion=dc, projector_distortion=dp, rotation=r, translation=t,
        **SIZE_KW)
    assert by_path == want and by_array == want
    # one 3×4 pose file
    want = cli_import(d, "pose", *intr, "--pose", str(files["pose"]), *SIZES)
    assert fc.Calibration.import_matrices(
        files["Kc"], files["Kp"], camera_distortion=files["Dc"],
        projector_distortion=files["Dp"], pose=files["pose"], **SIZE_KW) == want
    # the inverse pose, in metres, projector first; a depth range
    ri, ti = r.T, -r.T @ t / 1000.0
    inv = savetxt(d / "inv.txt", np.hstack([ri, ti[:, None]]))
    want = cli_import(d, "inv", *intr, "--pose", str(inv), "--convention",
                      "projector-to-camera", "--unit-mm", "1000", "--z-min", "650", "--z-max",
                      "900", *SIZES)
    got = fc.Calibration.import_matrices(
        kc, kp, camera_distortion=dc, projector_distortion=dp,
        pose=np.hstack([ri, ti[:, None]]).tolist(), convention="projector-to-camera",
        unit_mm=1000.0, depth_range=(650.0, 900.0), **SIZE_KW)
    assert got == want and got.depth_range == (650.0, 900.0)
    np.testing.assert_allclose(got.translation, t, atol=1e-9)
    # two world poses (a board pose of each device)
    rw = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    tw = np.array([10.0, -20.0, 700.0])
    cam_pose = np.hstack([rw, tw[:, None]])
    proj_pose = np.hstack([r @ rw, (r @ tw + t)[:, None]])
    cp, pp = savetxt(d / "cp.txt", cam_pose), savetxt(d / "pp.txt", proj_pose)
    want = cli_import(d, "world", *intr, "--camera-pose", str(cp), "--projector-pose", str(pp),
                      *SIZES)
    got = fc.Calibration.import_matrices(
        files["Kc"], files["Kp"], camera_distortion=files["Dc"],
        projector_distortion=files["Dp"], camera_pose=cp, projector_pose=pp, **SIZE_KW)
    assert got == want
    np.testing.assert_allclose(got.rotation, r, atol=1e-12)
    # projection matrices P = K [R | t]
    pc = savetxt(d / "Pc.txt", kc @ np.hstack([np.eye(3), np.zeros((3, 1))]))
    ppj = savetxt(d / "Pp.txt", kp @ np.hstack([r, t[:, None]]))
    want = cli_import(d, "proj", "--camera-projection", str(pc), "--camera-dist",
                      str(files["Dc"]), "--projector-projection", str(ppj), "--projector-dist",
                      str(files["Dp"]), *SIZES)
    got = fc.Calibration.import_projections(pc, ppj, camera_distortion=dc,
                                            projector_distortion=dp, **SIZE_KW)
    assert got == want
    np.testing.assert_allclose(got.camera_matrix, kc, rtol=1e-9)


def test_bad_import_input_raises_clearly(tmp_path: Path, rig: fc.Calibration) -> None:
    kc, kp = rig.camera_matrix, rig.projector_matrix
    with pytest.raises(fc.InvalidInputError, match="expected one pose"):
        fc.Calibration.import_matrices(kc, kp, **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="expected one pose"):
        fc.Calibration.import_matrices(kc, kp, pose=np.eye(4), rotation=np.eye(3),
                                       translation=[0, 0, 1], **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="go together"):
        fc.Calibration.import_matrices(kc, kp, rotation=np.eye(3), **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="convention"):
        fc.Calibration.import_matrices(kc, kp, pose=np.eye(4), convention="sideways", **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="camera_matrix"):
        fc.Calibration.import_matrices([["a", "b"]], kp, pose=np.eye(4), **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="dimensions"):
        fc.Calibration.import_matrices(np.zeros((3, 3, 3)), kp, pose=np.eye(4), **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="finite"):
        fc.Calibration.import_matrices(kc * np.nan, kp, pose=np.eye(4), **SIZE_KW)
    with pytest.raises(fc.InvalidInputError, match="camera"):
        fc.Calibration.import_matrices(np.eye(2), kp, pose=np.eye(4), **SIZE_KW)
    with pytest.raises(fc.FileError):
        fc.Calibration.import_matrices(tmp_path / "missing.txt", kp, pose=np.eye(4), **SIZE_KW)
    with pytest.raises(fc.FileError):
        fc.Calibration.load(tmp_path / "missing.yml")
    # a truncated YAML file
    text = rig.to_opencv_yaml()
    cut = tmp_path / "cut.yml"
    cut.write_text(text[: len(text) // 2])
    with pytest.raises(fc.InvalidInputError):
        fc.Calibration.load(cut)
    with pytest.raises(fc.InvalidInputError):
        fc.Calibration.from_opencv_yaml("%YAML:1.0\n---\nK1: [1, 2\n")
