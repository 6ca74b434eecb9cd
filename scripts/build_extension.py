"""Build the installable extension: one zip per Blender line and platform, with its scipy, OpenCV and numba wheels.

    python scripts/build_extension.py [--bpy-python .venv313/bin/python]   # = make extension
    python scripts/build_extension.py --update-manifest

Two lines (``LINES``): Blender 4.2 - 5.0 (CPython 3.11, numpy 1.26, pins in ``requirements.txt``)
and Blender 5.1 and later (CPython 3.13, numpy 2, pins in ``requirements-py313.txt``). Steps:
``pip download --only-binary=:all:`` the pinned scipy, opencv-python-headless, numba and llvmlite of each line for
every platform of the manifest into ``wheels/`` (kept as a cache; a wheel already there is not
fetched again), check that the manifest's ``wheels = [...]`` list names exactly those files
(``--update-manifest`` rewrites it), build ``dist/facerecon-<version>-<line>-<platform>.zip`` with
Blender's own ``blender_ext.py build --split-platforms`` from a staged copy whose manifest holds
the line's wheels and ``blender_version_min/max``, validate every zip with ``blender_ext.py
validate`` (of the line's bpy when its interpreter is given) and install this machine's zip of
each line into a throw-away Blender user folder of that line's bpy to prove it enables.

One zip per line, not one holding both: Blender picks wheels by their Python tag, but both
OpenCV wheels are abi3 (any CPython 3) and Blender then keeps the newest version, so a combined
zip would put OpenCV 4.14 (built for numpy 2) into Blender 4.2 - 5.0 as well.

The manifest's wheel list is committed, not generated at build time: the versions are pinned and
pip's choice for a pinned version and a fixed platform-tag list is fixed, so the list is
reproducible and a reader of the manifest sees what the zips carry. numpy is Blender's own and is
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
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "blender_manifest.toml"
WHEELS = ROOT / "wheels"
DIST = ROOT / "dist"
BUNDLED = ("scipy", "opencv-python-headless", "numba", "llvmlite")


@dataclass(frozen=True)
class Line:
    """One Blender line: its Python, the requirements file pinning its wheels, its version range.

    ``blender_max`` is exclusive, as in the manifest; ``None`` means no upper bound.
    """

    name: str
    python: str
    requirements: Path
    blender_min: str
    blender_max: str | None

    @property
    def python_tag(self) -> str:
        return "cp" + self.python.replace(".", "")


# Blender 4.2 - 5.0 run Python 3.11 with numpy 1.26; 5.1 and later run Python 3.13 with numpy 2.
LINES = (
    Line("blender4.2-5.0", "3.11", ROOT / "requirements.txt", "4.2.0", "5.1.0"),
    Line("blender5.1plus", "3.13", ROOT / "requirements-py313.txt", "5.1.0", None),
)

# pip platform tags per Blender platform, most preferred first. Linux: Blender 4.2+ needs glibc 2.28.
# macOS: the OpenCV wheels are built for macOS 13 (4.11; 4.14 on arm64) or 14 (4.14 on Intel, the
# only Intel build of it, hence listed last), scipy's for 10.13 - 12, so the zips need macOS 13, the
# Intel zip of the 5.1+ line macOS 14.
PIP_PLATFORMS = {
    "linux-x64": ("manylinux_2_28_x86_64", "manylinux_2_17_x86_64", "manylinux2014_x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_13_0_arm64", "macosx_12_0_arm64", "macosx_11_0_arm64"),
    "macos-x64": ("macosx_13_0_x86_64", "macosx_12_0_x86_64", "macosx_11_0_x86_64",
                  "macosx_10_15_x86_64", "macosx_10_14_x86_64", "macosx_10_13_x86_64", "macosx_14_0_x86_64"),
}


def line_for_python(version: tuple[int, int] = tuple(sys.version_info[:2])) -> Line:
    """The line whose Blender runs this Python version."""
    for line in LINES:
        if line.python == "{}.{}".format(*version):
            return line
    raise BuildError(f"no Blender line runs Python {version[0]}.{version[1]}; "
                     f"known: {', '.join(l.python for l in LINES)}")


class BuildError(RuntimeError):
    """A build step failed; the message says which and why."""


def blender_scripts_dir(python: str | None = None) -> Path:
    """Blender's ``scripts`` folder inside the bpy module of ``python`` (default: this one), found
    without importing bpy."""
    if python is not None and Path(python).resolve() != Path(sys.executable).resolve():
        out = subprocess.run([python, __file__, "--print-scripts-dir"], capture_output=True, text=True)
        if out.returncode != 0:
            raise BuildError(f"{python} has no bpy module:\n{out.stderr.strip()}")
        return Path(out.stdout.strip())
    spec = importlib.util.find_spec("bpy")
    if spec is not None and spec.submodule_search_locations:
        found = sorted(Path(next(iter(spec.submodule_search_locations))).glob("*/scripts"))
        if found:
            return found[-1]
    import bpy  # running inside a Blender binary: bpy is built in

    return Path(bpy.utils.system_resource("SCRIPTS"))


def blender_ext(*args: str, python: str | None = None) -> subprocess.CompletedProcess:
    """Run Blender's stdlib-only extension tool ``blender_ext.py`` (of ``python``'s bpy) with the
    official tag list."""
    scripts = blender_scripts_dir(python)
    tool = scripts / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"
    tags = scripts / "modules" / "_bpy_internal" / "extensions" / "tags.py"
    cmd = [python or sys.executable, str(tool), args[0], "--valid-tags", str(tags), *args[1:]]
    out = subprocess.run(cmd, capture_output=True, text=True)
    if out.returncode != 0 or "FATAL_ERROR" in out.stdout or "ERROR" in out.stderr:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{out.stdout}{out.stderr}")
    return out


def pinned_versions(requirements: Path = LINES[0].requirements) -> dict[str, str]:
    """``{name: version}`` of the bundled packages, read from the ``==`` pins of a requirements file."""
    pins = {}
    for line in requirements.read_text().splitlines():
        m = re.match(r"^\s*([A-Za-z0-9_.-]+)\s*==\s*([^\s;#]+)", line)
        if m:
            pins[_normalize(m.group(1))] = m.group(2)
    missing = [n for n in BUNDLED if _normalize(n) not in pins]
    if missing:
        raise BuildError(f"{requirements.name} has no '==' pin for {', '.join(missing)}")
    return {n: pins[_normalize(n)] for n in BUNDLED}


def _normalize(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def _wheel_tags(filename: str) -> tuple[str, str, set[str]]:
    """(distribution, version, platform tags) of a wheel filename."""
    parts = filename[: -len(".whl")].split("-")
    return _normalize(parts[0]), parts[1], set(parts[-1].split("."))


def wheel_fits_python(filename: str, python: str) -> bool:
    """True when the wheel runs on CPython ``python`` ("3.13"): built for it, or a stable-ABI
    (``abi3``) wheel built for that version or an older 3.x, as Blender decides."""
    py_tags, abi_tags = (set(t.split(".")) for t in filename[: -len(".whl")].split("-")[-3:-1])
    major, minor = (int(x) for x in python.split("."))
    if f"cp{major}{minor}" in py_tags or f"py{major}" in py_tags or f"py{major}{minor}" in py_tags:
        return True
    older = [int(t[3:]) for t in py_tags if re.fullmatch(rf"cp{major}\d+", t)]
    return "abi3" in abi_tags and any(v <= minor for v in older)


def find_cached_wheel(name: str, version: str, platform: str, folder: Path = WHEELS,
                      python: str = LINES[0].python) -> Path | None:
    """The wheel of ``name==version`` for ``platform`` and CPython ``python`` already in ``folder``."""
    tags = PIP_PLATFORMS[platform]
    hits = []
    for path in folder.glob("*.whl") if folder.is_dir() else ():
        dist, ver, plats = _wheel_tags(path.name)
        if dist == _normalize(name) and ver == version and plats & set(tags) and wheel_fits_python(path.name, python):
            rank = min(tags.index(p) for p in plats & set(tags))
            hits.append((rank, path.name, path))
    return min(hits)[2] if hits else None


def ensure_wheel(name: str, version: str, platform: str, folder: Path = WHEELS,
                 python: str = LINES[0].python) -> Path:
    """The cached wheel, or the one ``pip download --only-binary=:all:`` picks for ``platform``."""
    cached = find_cached_wheel(name, version, platform, folder, python)
    if cached is not None:
        return cached
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".download-") as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--python-version", python, "--implementation", "cp", "--dest", tmp]
        for tag in PIP_PLATFORMS[platform]:
            cmd += ["--platform", tag]
        cmd.append(f"{name}=={version}")
        out = subprocess.run(cmd, capture_output=True, text=True)
        got = list(Path(tmp).glob("*.whl"))
        if out.returncode != 0 or len(got) != 1:
            raise BuildError(f"pip download {name}=={version} for {platform}, Python {python} failed:\n"
                             f"{out.stderr.strip()}")
        target = folder / got[0].name
        shutil.move(str(got[0]), target)
    return target


def platform_wheels(platform: str, line: Line = LINES[0], folder: Path = WHEELS) -> list[Path]:
    """The bundled wheels of one platform and line, downloading the missing ones."""
    return [ensure_wheel(n, v, platform, folder, line.python) for n, v in pinned_versions(line.requirements).items()]


def manifest_text_with(text: str, wheels: list[str], platforms: list[str] | None = None,
                       line: Line | None = None) -> str:
    """Manifest ``text`` with its ``wheels`` (and optionally ``platforms`` and the Blender version
    range of ``line``) replaced."""
    body = "".join(f'\n  "./wheels/{w}",' for w in wheels)
    text, n = re.subn(r"(?ms)^wheels\s*=\s*\[.*?\]", f"wheels = [{body}\n]" if wheels else "wheels = []", text)
    if n != 1:
        raise BuildError("blender_manifest.toml has no top-level 'wheels = [...]' list")
    if platforms is not None:
        listed = ", ".join(f'"{p}"' for p in platforms)
        text, n = re.subn(r"(?m)^platforms\s*=\s*\[.*?\]", f"platforms = [{listed}]", text)
        if n != 1:
            raise BuildError("blender_manifest.toml has no 'platforms = [...]' line")
    if line is not None:
        text = re.sub(r"(?m)^blender_version_max\s*=.*\n", "", text)
        bound = f'blender_version_min = "{line.blender_min}"'
        if line.blender_max is not None:
            bound += f'\nblender_version_max = "{line.blender_max}"'
        text, n = re.subn(r"(?m)^blender_version_min\s*=.*$", bound, text)
        if n != 1:
            raise BuildError("blender_manifest.toml has no 'blender_version_min' line")
    return text


def read_manifest(path: Path = MANIFEST) -> dict:
    return tomllib.loads(path.read_text())


def host_platform() -> str:
    """This machine's Blender platform id (e.g. ``linux-x64``)."""
    machine = host.machine().lower()
    arch = "arm64" if machine in ("arm64", "aarch64") else "x64"
    system = {"linux": "linux", "darwin": "macos", "win32": "windows"}.get(sys.platform, sys.platform)
    return f"{system}-{arch}"


def zip_name(line: Line, platform: str, manifest: dict | None = None) -> str:
    """``facerecon-<version>-<line>-<platform>.zip``, e.g. ``facerecon-0.2.0-blender5.1plus-linux_x64.zip``."""
    manifest = manifest or read_manifest()
    return f"{manifest['id']}-{manifest['version']}-{line.name}-{platform.replace('-', '_')}.zip"


def build_line(line: Line, platforms: list[str], output_dir: Path) -> list[Path]:
    """The zips of ``line`` for ``platforms``, built from the working tree.

    The source is staged in a temporary folder whose manifest lists these platforms, the line's
    wheels (symlinked from the cache) and its Blender version range; ``blender_ext.py build
    --split-platforms`` makes one zip per platform.
    """
    wheels = {p: platform_wheels(p, line) for p in platforms}
    manifest = read_manifest()
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    skip = {".git", "wheels", "dist", "build", ".pytest_cache", ".hypothesis"}
    with tempfile.TemporaryDirectory(prefix="facerecon-stage-") as tmp:
        stage = Path(tmp) / "src"
        shutil.copytree(ROOT, stage, symlinks=True, ignore=lambda d, names: [
            n for n in names if Path(d) == ROOT and (n in skip or n.startswith(".venv"))])
        (stage / "wheels").mkdir()
        names = sorted({w.name for ws in wheels.values() for w in ws})
        for ws in wheels.values():
            for w in ws:
                if not (stage / "wheels" / w.name).exists():
                    (stage / "wheels" / w.name).symlink_to(w.resolve())
        (stage / "blender_manifest.toml").write_text(
            manifest_text_with(MANIFEST.read_text(), names, platforms, line))
        built = Path(tmp) / "out"
        built.mkdir()
        if len(platforms) == 1:
            blender_ext("build", "--source-dir", str(stage), "--output-filepath", str(built / "one.zip"))
            made = {platforms[0]: built / "one.zip"}
        else:
            blender_ext("build", "--source-dir", str(stage), "--output-dir", str(built), "--split-platforms")
            made = {p: built / f"{manifest['id']}-{manifest['version']}-{p.replace('-', '_')}.zip" for p in platforms}
        targets = []
        for platform, path in made.items():
            if not path.is_file():
                raise BuildError(f"blender_ext.py made no zip for {platform}: {sorted(built.glob('*'))}")
            target = output_dir / zip_name(line, platform, manifest)
            shutil.move(str(path), target)
            targets.append(target)
    return targets


def build_single_platform(platform: str, output_dir: Path, line: Line | None = None) -> Path:
    """The zip of one platform for ``line`` (default: the line of this Python), used by the Blender tests."""
    return build_line(line or line_for_python(), [platform], output_dir)[0]


CHECK_INSTALL = r"""
import glob, os, sys, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="facerecon-check-")
import bpy
res = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
enabled = "bl_ext.user_default." + sys.argv[2] in bpy.context.preferences.addons
site = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                    "python{}.{}".format(*sys.version_info[:2]), "site-packages")
libs = sorted(os.path.basename(d)[: -len(".dist-info")] for d in glob.glob(os.path.join(site, "*.dist-info")))
ops = sorted(dir(bpy.ops.facerecon))
ok = res == {"FINISHED"} and enabled and hasattr(bpy.types, "FACERECON_PT_main") and len(libs) == int(sys.argv[3])
print("Blender {} (Python {}.{}): {} enabled={} operators={} wheels={}".format(
    bpy.app.version_string, *sys.version_info[:2], res, enabled, len(ops), ",".join(libs)))
sys.exit(0 if ok else 1)
"""


def check_install(zip_path: Path, python: str | None = None) -> str:
    """Install and enable ``zip_path`` in a fresh bpy process (``python``'s) with a throw-away user folder."""
    out = subprocess.run([python or sys.executable, "-c", CHECK_INSTALL, str(zip_path), read_manifest()["id"], str(len(BUNDLED))],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise BuildError(f"installing {zip_path.name} failed:\n{out.stdout}{out.stderr[-2000:]}")
    return out.stdout.strip().splitlines()[-1]


def python_version_of(python: str) -> str:
    out = subprocess.run([python, "-c", "import sys; print('{}.{}'.format(*sys.version_info[:2]))"],
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise BuildError(f"cannot run {python}: {out.stderr.strip()}")
    return out.stdout.strip()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--update-manifest", action="store_true",
                        help="rewrite the manifest's wheels list to the downloaded files")
    parser.add_argument("--no-install-check", action="store_true",
                        help="skip installing this platform's zips into throw-away Blender user folders")
    parser.add_argument("--bpy-python", action="append", default=[], metavar="PYTHON",
                        help="another interpreter with a bpy module (e.g. .venv313/bin/python): the zips of "
                             "its line are validated with its blender_ext.py and installed into its bpy")
    parser.add_argument("--print-scripts-dir", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.print_scripts_dir:
        print(blender_scripts_dir())
        return 0

    interpreters = {line_for_python().python: sys.executable}
    for python in args.bpy_python:
        interpreters[line_for_python(tuple(int(x) for x in python_version_of(python).split("."))).python] = python

    manifest = read_manifest()
    platforms = list(manifest.get("platforms", ()))
    for p in platforms:
        if p not in PIP_PLATFORMS:
            raise BuildError(f"no pip platform tags known for manifest platform '{p}'")
    wanted = sorted({w.name for line in LINES for p in platforms for w in platform_wheels(p, line)})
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
    for old in DIST.glob(f"{manifest['id']}-*.zip"):
        old.unlink()
    for line in LINES:
        python = interpreters.get(line.python)
        tool = f"blender_ext.py of bpy {blender_scripts_dir(python).parent.name}"
        print(f"{line.name}: Blender >= {line.blender_min}{f', < {line.blender_max}' if line.blender_max else ''}, "
              f"Python {line.python}, {', '.join(f'{n} {v}' for n, v in pinned_versions(line.requirements).items())}")
        for z in build_line(line, platforms, DIST):
            blender_ext("validate", str(z), python=python)
            print(f"  {z.relative_to(ROOT)}  {z.stat().st_size / 1e6:6.1f} MB  valid ({tool})")
        mine = DIST / zip_name(line, host_platform(), manifest)
        if args.no_install_check or not mine.exists():
            continue
        if python is None:
            print(f"  not installed: no Python {line.python} with bpy given (--bpy-python)")
            continue
        print(f"  installed {mine.name} in a sandboxed bpy: {check_install(mine, python)}")
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except BuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
