"""The committed manifest and the build script agree with the pinned requirements."""

import sys
import tomllib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import build_extension as be  # noqa: E402


def test_manifest_lists_one_wheel_per_bundled_package_and_platform_at_the_pinned_version():
    manifest = be.read_manifest()
    pins = be.pinned_versions()
    assert set(manifest["platforms"]) == set(be.PIP_PLATFORMS)
    names = [Path(w).name for w in manifest["wheels"]]
    for platform, tags in be.PIP_PLATFORMS.items():
        for package, version in pins.items():
            hits = [n for n in names
                    if be._wheel_tags(n)[0] == be._normalize(package) and be._wheel_tags(n)[2] & set(tags)]
            assert len(hits) == 1, (platform, package, hits)
            assert be._wheel_tags(hits[0])[1] == version
    assert not any(be._wheel_tags(n)[0] == "numpy" for n in names)
    assert len(names) == len(pins) * len(be.PIP_PLATFORMS)


def test_manifest_text_rewrite_keeps_everything_else(tmp_path):
    text = be.MANIFEST.read_text()
    new = be.manifest_text_with(text, ["a-1.0-py3-none-any.whl"], ["linux-x64"])
    parsed, original = tomllib.loads(new), tomllib.loads(text)
    assert parsed["wheels"] == ["./wheels/a-1.0-py3-none-any.whl"] and parsed["platforms"] == ["linux-x64"]
    for key in ("id", "version", "build", "permissions", "blender_version_min", "license"):
        assert parsed[key] == original[key]
    assert tomllib.loads(be.manifest_text_with(new, []))["wheels"] == []


def test_cached_wheel_lookup_prefers_the_listed_tag_order(tmp_path):
    for name in ("scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl", "scipy-1.15.3-cp311-cp311-macosx_14_0_arm64.whl",
                 "scipy-1.14.0-cp311-cp311-macosx_12_0_arm64.whl", "scipy-1.15.3-cp311-cp311-win_amd64.whl"):
        (tmp_path / name).touch()
    hit = be.find_cached_wheel("scipy", "1.15.3", "macos-arm64", tmp_path)
    assert hit.name == "scipy-1.15.3-cp311-cp311-macosx_12_0_arm64.whl"
    assert be.find_cached_wheel("scipy", "1.15.3", "linux-x64", tmp_path) is None


def test_missing_pin_is_an_error(tmp_path):
    req = tmp_path / "requirements.txt"
    req.write_text("numpy==1.26.4\nscipy>=1.15\n")
    with pytest.raises(be.BuildError, match="scipy"):
        be.pinned_versions(req)
