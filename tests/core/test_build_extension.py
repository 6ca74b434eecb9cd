"""The committed manifest and the build script agree with the pinned requirements."""

import sys
import tomllib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import build_extension as be  # noqa: E402


def test_manifest_lists_one_wheel_per_bundled_package_platform_and_line_at_the_pinned_version():
    manifest = be.read_manifest()
    assert set(manifest["platforms"]) == set(be.PIP_PLATFORMS)
    names = [Path(w).name for w in manifest["wheels"]]
    for line in be.LINES:
        pins = be.pinned_versions(line.requirements)
        for platform, tags in be.PIP_PLATFORMS.items():
            for package, version in pins.items():
                hits = [n for n in names
                        if be._wheel_tags(n)[0] == be._normalize(package) and be._wheel_tags(n)[2] & set(tags)
                        and be._wheel_tags(n)[1] == version and be.wheel_fits_python(n, line.python)]
                assert len(hits) == 1, (line.name, platform, package, hits)
    assert not any(be._wheel_tags(n)[0] == "numpy" for n in names)
    assert len(names) == len(set(names)) == len(be.BUNDLED) * len(be.PIP_PLATFORMS) * len(be.LINES)


def test_lines_pin_a_face_detecting_opencv_and_their_own_python():
    """OpenCV 5.x has no CascadeClassifier: neither line may bundle it. Each line's scipy wheels
    are built for its own Python only (Blender installs by the wheel's Python tag)."""
    assert [line.python for line in be.LINES] == ["3.11", "3.13"]
    for line in be.LINES:
        opencv = be.pinned_versions(line.requirements)["opencv-python-headless"]
        assert opencv.split(".")[0] == "4", (line.name, opencv)
    names = [Path(w).name for w in be.read_manifest()["wheels"] if "scipy" in w]
    for line, other in (be.LINES, be.LINES[::-1]):
        ours = [n for n in names if be._wheel_tags(n)[1] == be.pinned_versions(line.requirements)["scipy"]]
        assert ours and all(be.wheel_fits_python(n, line.python) and not be.wheel_fits_python(n, other.python)
                            for n in ours)


def test_wheel_python_compatibility_follows_blender():
    assert be.wheel_fits_python("scipy-1.15.3-cp311-cp311-win_amd64.whl", "3.11")
    assert not be.wheel_fits_python("scipy-1.15.3-cp311-cp311-win_amd64.whl", "3.13")
    assert be.wheel_fits_python("opencv_python_headless-4.14.0.94-cp37-abi3-win_amd64.whl", "3.13")
    assert be.wheel_fits_python("opencv_python_headless-4.14.0.94-cp37-abi3-win_amd64.whl", "3.11")
    assert not be.wheel_fits_python("x-1.0-cp314-abi3-win_amd64.whl", "3.13")
    assert be.wheel_fits_python("x-1.0-py3-none-any.whl", "3.13")
    assert be.line_for_python((3, 13)).blender_min == "5.1.0"
    assert be.line_for_python((3, 11)).blender_max == "5.1.0"
    with pytest.raises(be.BuildError, match="3.12"):
        be.line_for_python((3, 12))


def test_zip_names_say_line_and_platform():
    manifest = {"id": "facerecon", "version": "0.2.0"}
    assert be.zip_name(be.LINES[1], "linux-x64", manifest) == "facerecon-0.2.0-blender5.1plus-linux_x64.zip"
    assert be.zip_name(be.LINES[0], "macos-arm64", manifest) == "facerecon-0.2.0-blender4.2-5.0-macos_arm64.zip"


def test_manifest_text_rewrite_keeps_everything_else(tmp_path):
    text = be.MANIFEST.read_text()
    new = be.manifest_text_with(text, ["a-1.0-py3-none-any.whl"], ["linux-x64"])
    parsed, original = tomllib.loads(new), tomllib.loads(text)
    assert parsed["wheels"] == ["./wheels/a-1.0-py3-none-any.whl"] and parsed["platforms"] == ["linux-x64"]
    for key in ("id", "version", "build", "permissions", "blender_version_min", "license"):
        assert parsed[key] == original[key]
    assert tomllib.loads(be.manifest_text_with(new, []))["wheels"] == []


@pytest.mark.parametrize("line, lo, hi", [(be.LINES[0], "4.2.0", "5.1.0"), (be.LINES[1], "5.1.0", None)])
def test_manifest_rewrite_sets_the_line_version_range(line, lo, hi):
    text = be.manifest_text_with(be.MANIFEST.read_text(), ["a-1.0-py3-none-any.whl"], None, line)
    parsed = tomllib.loads(text)
    assert parsed["blender_version_min"] == lo and parsed.get("blender_version_max") == hi
    again = tomllib.loads(be.manifest_text_with(text, [], None, be.LINES[1 - be.LINES.index(line)]))
    assert again["blender_version_min"] != lo


def test_cached_wheel_lookup_prefers_the_listed_tag_order(tmp_path):
    for name in ("scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl", "scipy-1.15.3-cp311-cp311-macosx_14_0_arm64.whl",
                 "scipy-1.14.0-cp311-cp311-macosx_12_0_arm64.whl", "scipy-1.15.3-cp311-cp311-win_amd64.whl"):
        (tmp_path / name).touch()
    hit = be.find_cached_wheel("scipy", "1.15.3", "macos-arm64", tmp_path)
    assert hit.name == "scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl"
    assert be.find_cached_wheel("scipy", "1.15.3", "linux-x64", tmp_path) is None
    assert be.find_cached_wheel("scipy", "1.15.3", "macos-arm64", tmp_path, python="3.13") is None


def test_missing_pin_is_an_error(tmp_path):
    req = tmp_path / "requirements.txt"
    req.write_text("numpy==1.26.4\nscipy>=1.15\n")
    with pytest.raises(be.BuildError, match="requirements.txt has no '==' pin for scipy"):
        be.pinned_versions(req)
