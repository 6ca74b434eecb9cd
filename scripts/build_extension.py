"""Build the installable extension: one zip per platform, with its scipy and OpenCV wheels.

    python scripts/build_extension.py            # = make extension
    python scripts/build_extension.py --update-manifest

Steps: ``pip download --only-binary=:all:`` the scipy and opencv-python-headless versions pinned in
``requirements.txt`` for every platform of the manifest (CPython 3.11, Blender 4.2 - 5.0) into
``wheels/`` (kept as a cache; a wheel already there is not fetched again), check that the manifest's
``wheels = [...]`` list names exactly those files (``--update-manifest`` rewrites it), build
``dist/facerecon-<version>-<platform>.zip`` with Blender's own ``blender_ext.py build
--split-platforms``, validate every zip with ``blender_ext.py validate`` and install the zip of this
machine's platform into a throw-away Blender user folder to prove it enables.

The manifest's wheel list is committed, not generated at build time: the versions are pinned and
pip's choice for a pinned version and a fixed platform-tag list is fixed, so the list is
reproducible and a reader of the manifest sees what the zip carries. numpy is Blender's own and is
never bundled.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import platform as host
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "blender_manifest.toml"
WHEELS = ROOT / "wheels"
DIST = ROOT / "dist"
BUNDLED = ("scipy", "opencv-python-headless")
PYTHON_VERSION = "3.11"

# pip platform tags per Blender platform, most preferred first. Linux: Blender 4.2+ needs glibc 2.28.
# macOS: the pinned OpenCV wheels are built for macOS 13, scipy's arm64 ones for 12, so these zips
# need macOS 13 or newer.
PIP_PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_13_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"),
    "macos-x64": ("macosx_13_0_x86_64", "macosx_12_0_x86_64", "macosx_11_0_x86_64",
                  "macosx_10_15_x86_64", "macosx_10_14_x86_64", "macosx_10_13_x86_64"),
}


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


def blender_scripts_dir() -> Path:
    """Blender's ``scripts`` folder inside the installed bpy module (no bpy import needed)."""
    spec = importlib.util.find_spec("bpy")
    if spec is not None and spec.submodule_search_locations:
        found = sorted(Path(next(iter(spec.submodule_search_locations))).glob("*/scripts"))
        if found:
            return found[-1]
    import bpy  # running inside a Blender binary: bpy is built in

    return Path(bpy.utils.system_resource("SCRIPTS"))


def blender_ext(*args: str) -> subprocess.CompletedProcess:
    """Run Blender's stdlib-only extension tool ``blender_ext.py`` with the official tag list."""
    scripts = blender_scripts_dir()
    tool = scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    tags = scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    cmd = [sys.executable, str(tool), args[0], "--valid-tags", str(tags), *args[1:]]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0 or "FATAL_ERROR" in out.stdout or "ERROR" in out.stderr:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{out.stdout}{out.stderr}")
    return out


def pinned_versions(requirements: Path = ROOT / "requirements.txt") -> dict[str, str]:
    """``{name: version}`` of the bundled packages, read from the ``==`` pins of requirements.txt."""
    pins = {}
    for line in requirements.read_text().splitlines():
        m = re.match(r"^\s*([A-Za-z0-9_.-]+)\s*==\s*([^\s;#]+)", line)
        if m:
            pins[_normalize(m.group(1))] = m.group(2)
    missing = [n for n in BUNDLED if _normalize(n) not in pins]
    if missing:
        raise BuildError(f"requirements.txt has no '==' pin for {', '.join(missing)}")
    return {n: pins[_normalize(n)] for n in BUNDLED}


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def _wheel_tags(filename: str) -> tuple[str, str, set[str]]:
    """(distribution, version, platform tags) of a wheel filename."""
    parts = filename[: -len(".whl")].split("-")
    return _normalize(parts[0]), parts[1], set(parts[-1].split("."))


def find_cached_wheel(name: str, version: str, platform: str, folder: Path = WHEELS) -> Path | None:
    """The wheel of ``name==version`` for ``platform`` already in ``folder``, if any."""
    tags = PIP_PLATFORMS[platform]
    hits = []
    for path in folder.glob("*.whl") if folder.is_dir() else ():
        dist, ver, plats = _wheel_tags(path.name)
        if dist == _normalize(name) and ver == version and plats & set(tags):
            rank = min(tags.index(p) for p in plats & set(tags))
            hits.append((rank, path.name, path))
    return min(hits)[2] if hits else None


def ensure_wheel(name: str, version: str, platform: str, folder: Path = WHEELS) -> Path:
    """The cached wheel, or the one ``pip download --only-binary=:all:`` picks for ``platform``."""
    cached = find_cached_wheel(name, version, platform, folder)
    if cached is not None:
        return cached
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".download-") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--python-version", PYTHON_VERSION, "--implementation", "cp", "--dest", tmp]
        for tag in PIP_PLATFORMS[platform]:
            cmd += ["--platform", tag]
        cmd.append(f"{name}=={version}")
        out = subprocess.run(cmd, capture_output=True, text=True)
        got = list(Path(tmp).glob("*.whl"))
        if out.returncode != 0 or len(got) != 1:
            raise BuildError(f"pip download {name}=={version} for {platform} failed:\n{out.stderr.strip()}")
        target = folder / got[0].name
        shutil.move(str(got[0]), target)
    return target


def platform_wheels(platform: str, folder: Path = WHEELS) -> list[Path]:
    """The bundled wheels of one platform, downloading the missing ones."""
    return [ensure_wheel(n, v, platform, folder) for n, v in pinned_versions().items()]


def manifest_text_with(text: str, wheels: list[str], platforms: list[str] | None = None) -> str:
    """Manifest ``text`` with its ``wheels`` (and optionally ``platforms``) list replaced."""
    body = "".join(f'\n  "./wheels/{w}",' for w in wheels)
    text, n = re.subn(r"(?ms)^wheels\s*=\s*\[.*?\]", f"wheels = [{body}\n]" if wheels else "wheels = []", text)
    if n != 1:
        raise BuildError("blender_manifest.toml has no top-level 'wheels = [...]' list")
    if platforms is not None:
        listed = ", ".join(f'"{p}"' for p in platforms)
        text, n = re.subn(r"(?m)^platforms\s*=\s*\[.*?\]", f"platforms = [{listed}]", text)
        if n != 1:
            raise BuildError("blender_manifest.toml has no 'platforms = [...]' line")
    return text


def read_manifest(path: Path = MANIFEST) -> dict:
    return tomllib.loads(path.read_text())


def host_platform() -> str:
    """This machine's Blender platform id (e.g. ``linux-x64``)."""
    machine = host.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{system}-{arch}"


def build_single_platform(platform: str, output_dir: Path) -> Path:
    """A zip for one platform only, built from the working tree (used by the Blender tests).

    The source is staged in a temporary folder whose manifest lists just this platform and its
    wheels (symlinked from the cache), so the other platforms' wheels need not be downloaded.
    """
    wheels = platform_wheels(platform)
    manifest = read_manifest()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    skip = {".git", ".venv", "wheels", "dist", "build", ".pytest_cache", ".hypothesis"}
    with tempfile.TemporaryDirectory(prefix="facerecon-stage-") as tmp:
        stage = Path(tmp) / "src"
        shutil.copytree(ROOT, stage, symlinks=True,
                        ignore=lambda d, names: [n for n in names if Path(d) == ROOT and n in skip])
        (stage / "wheels").mkdir()
        for w in wheels:
            (stage / "wheels" / w.name).symlink_to(w.resolve())
        (stage / "blender_manifest.toml").write_text(
            manifest_text_with(MANIFEST.read_text(), [w.name for w in wheels], [platform]))
        target = output_dir / f"{manifest['id']}-{manifest['version']}-{platform.replace('-', '_')}.zip"
        blender_ext("build", "--source-dir", str(stage), "--output-filepath", str(target))
    return target


def check_install(zip_path: Path) -> str:
    """Install and enable ``zip_path`` in a fresh bpy process with a throw-away user folder."""
    program = r"""
import os, sys, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="facerecon-check-")
import bpy, addon_utils
res = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
mod = "bl_ext.user_default." + sys.argv[2]
enabled = mod in bpy.context.preferences.addons
site = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib", "python3.11", "site-packages")
libs = sorted(n for n in ("scipy", "cv2") if os.path.isdir(os.path.join(site, n)))
print(res, enabled, hasattr(bpy.types, "FACERECON_PT_main"), ",".join(libs))
sys.exit(0 if res == {"FINISHED"} and enabled and hasattr(bpy.types, "FACERECON_PT_main") and len(libs) == 2 else 1)
"""
    out = subprocess.run([sys.executable, "-c", program, str(zip_path), read_manifest()["id"]],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise BuildError(f"installing {zip_path.name} failed:\n{out.stdout}{out.stderr[-2000:]}")
    return out.stdout.strip().splitlines()[-1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--update-manifest", action="store_true",
                        help="rewrite the manifest's wheels list to the downloaded files")
    parser.add_argument("--no-install-check", action="store_true",
                        help="skip installing this platform's zip into a throw-away Blender user folder")
    args = parser.parse_args(argv)

    manifest = read_manifest()
    platforms = list(manifest.get("platforms", ()))
    wanted = []
    for p in platforms:
        if p not in PIP_PLATFORMS:
            raise BuildError(f"no pip platform tags known for manifest platform '{p}'")
        wanted += [w.name for w in platform_wheels(p)]
    wanted = sorted(set(wanted))
    listed = sorted(os.path.basename(w) for w in manifest.get("wheels", ()))
    if listed != wanted:
        if not args.update_manifest:
            raise BuildError(
                "blender_manifest.toml 'wheels' does not match the pinned downloads; "
                "run: python scripts/build_extension.py --update-manifest\n"
                f"  listed: {listed}\n  wanted: {wanted}")
        MANIFEST.write_text(manifest_text_with(MANIFEST.read_text(), wanted))
        print(f"updated {MANIFEST.name}: {len(wanted)} wheels")

    DIST.mkdir(exist_ok=True)
    prefix = f"{manifest['id']}-{manifest['version']}"
    for old in DIST.glob(f"{prefix}-*.zip"):
        old.unlink()
    blender_ext("build", "--source-dir", str(ROOT), "--output-dir", str(DIST), "--split-platforms")
    zips = sorted(DIST.glob(f"{prefix}-*.zip"))
    if len(zips) != len(platforms):
        raise BuildError(f"expected {len(platforms)} zips in {DIST}, found {[z.name for z in zips]}")
    for z in zips:
        blender_ext("validate", str(z))
        print(f"{z.relative_to(ROOT)}  {z.stat().st_size / 1e6:6.1f} MB  valid")
    if not args.no_install_check:
        mine = DIST / f"{prefix}-{host_platform().replace('-', '_')}.zip"
        if mine.exists():
            print(f"installed {mine.name} in a sandboxed bpy: {check_install(mine)}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
