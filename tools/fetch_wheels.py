"""Download the wheels the extension bundles, and keep the manifest's ``wheels`` list in step.

The pins below are the single source of truth: ``make wheels`` downloads them into ``wheels/``
(ignored by git) and then checks that ``blender_manifest.toml`` lists exactly one wheel for every
(distribution, Python, platform) the extension supports, and that each listed file is on disk.
Blender's packager (``blender_ext.py build --split-platforms``) then copies into each platform's
zip the listed wheels whose platform tag matches.

numpy is never bundled: Blender ships its own, and a second copy in the extension's site-packages
would shadow it with an ABI it was not built against.

Usage, from the repository root::

    python tools/fetch_wheels.py                   # download, then check the manifest
    python tools/fetch_wheels.py --write-manifest  # download, then rewrite the manifest's list
    python tools/fetch_wheels.py --check           # offline: manifest vs pins, files on disk
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
MANIFEST_PATH = REPO_ROOT / "blender_manifest.toml"
WHEELS_DIR = REPO_ROOT / "wheels"

# Python versions of the Blender releases we target: 4.2 to 5.0 ship CPython 3.11, 5.1 ships 3.13.
PYTHON_VERSIONS: tuple[str, ...] = ("3.11", "3.13")

# Blender platform -> the pip ``--platform`` tags to ask for (best first).
PLATFORM_TAGS: dict[str, tuple[str, ...]] = {
    "linux-x64": (
        "manylinux_2_28_x86_64",
        "manylinux_2_27_x86_64",
        "manylinux_2_17_x86_64",
        "manylinux2014_x86_64",
    ),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx_11_0_arm64",),
}

# pyopencl and its run-time closure (numpy excluded, see the module docstring). pyopencl and
# siphash24 are compiled: PyPI has cp311 and cp313 wheels of these exact versions for all three
# platforms (manylinux x86_64, win_amd64, macosx_11_0_arm64). The others are py3-none-any.
PINS: dict[str, str] = {
    "pyopencl": "2026.1.5",
    "pytools": "2026.1.1",
    "platformdirs": "4.14.10",
    "siphash24": "1.9",
    "typing_extensions": "4.16.0",
}

# Distributions bundled for one platform only: PoCL, a CPU OpenCL driver, so that the add-on
# works on Linux machines without a vendor OpenCL driver.
PLATFORM_ONLY_PINS: dict[str, dict[str, str]] = {
    "linux-x64": {"pocl-binary-distribution": "3.0"},
}

NEVER_BUNDLE: frozenset[str] = frozenset({"numpy"})


def normalize_name(name: str) -> str:
    """Distribution name as wheel filenames spell it (PEP 427 escaping, lower case)."""
    return re.sub(r"[-_.]+", "_", name).lower()


@dataclass(frozen=True)
class WheelName:
    """The fields of a wheel filename, ``{dist}-{version}(-{build})?-{py}-{abi}-{platform}.whl``."""

    filename: str
    distribution: str  # normalized, see `normalize_name`
    version: str
    python_tags: frozenset[str]  # e.g. {"cp311"} or {"py2", "py3"}
    abi_tags: frozenset[str]
    platform_tags: frozenset[str]  # e.g. {"manylinux_2_27_x86_64", "manylinux_2_28_x86_64"}

    @classmethod
    def parse(cls, filename: str) -> WheelName:
        if not filename.endswith(".whl"):
            raise ValueError(f"wheel filename: expected a name ending in .whl, got {filename!r}")
        parts = filename[: -len(".whl")].split("-")
        if len(parts) not in (5, 6):
            raise ValueError(
                f"wheel filename: expected dist-version(-build)-py-abi-platform, got {filename!r}"
            )
        return cls(
            filename=filename,
            distribution=normalize_name(parts[0]),
            version=parts[1],
            python_tags=frozenset(parts[-3].split(".")),
            abi_tags=frozenset(parts[-2].split(".")),
            platform_tags=frozenset(parts[-1].split(".")),
        )

    def supports_python(self, python_version: str) -> bool:
        major, minor = python_version.split(".")
        if f"cp{major}{minor}" in self.python_tags:
            # A cpXY wheel is built for exactly that interpreter unless it uses the stable ABI.
            return True
        if f"abi{major}" in self.abi_tags:
            return any(
                tag.startswith(f"cp{major}") and int(tag[3:] or 0) <= int(minor)
                for tag in self.python_tags
            )
        return f"py{major}" in self.python_tags or f"py{major}{minor}" in self.python_tags

    def supports_platform(self, blender_platform: str) -> bool:
        """Same matching rule as Blender's packager, restricted to the platforms we ship."""
        for tag in self.platform_tags:
            if tag == "any":
                return True
            if (
                blender_platform == "linux-x64"
                and tag.startswith("manylinux")
                and (tag.endswith("_x86_64"))
            ):
                return True
            if blender_platform == "windows-x64" and tag == "win_amd64":
                return True
            if (
                blender_platform == "macos-arm64"
                and tag.startswith("macosx_")
                and (tag.endswith("_arm64") or tag.endswith("_universal2"))
            ):
                return True
        return False


def required_slots() -> list[tuple[str, str, str, str]]:
    """Every (distribution, version, python, blender platform) the manifest must cover."""
    slots = []
    for platform in PLATFORM_TAGS:
        pins = {**PINS, **PLATFORM_ONLY_PINS.get(platform, {})}
        for dist, version in pins.items():
            for python in PYTHON_VERSIONS:
                slots.append((normalize_name(dist), version, python, platform))
    return slots


def read_manifest_wheels(manifest_path: Path = MANIFEST_PATH) -> list[str]:
    with manifest_path.open("rb") as fh:
        manifest = tomllib.load(fh)
    return list(manifest.get("wheels", []))


def check_wheel_list(wheels: list[str]) -> list[str]:
    """Problems with a manifest ``wheels`` list against the pins; empty when it agrees.

    Agreeing means: every entry is ``./wheels/<file>``, parses, is a pinned distribution at its
    pinned version, is needed by some (python, platform) slot, is listed once, is never numpy;
    and every slot of `required_slots` is covered by exactly one entry.
    """
    problems: list[str] = []
    parsed: list[WheelName] = []
    allowed_versions = {normalize_name(d): v for d, v in PINS.items()}
    for platform_pins in PLATFORM_ONLY_PINS.values():
        allowed_versions.update({normalize_name(d): v for d, v in platform_pins.items()})
    never = {normalize_name(d) for d in NEVER_BUNDLE}

    if len(set(wheels)) != len(wheels):
        problems.append("wheels: some entries are listed more than once")
    for entry in wheels:
        if not entry.startswith("./wheels/") or "/" in entry[len("./wheels/") :]:
            problems.append(f"wheels: expected entries like './wheels/<file>.whl', got {entry!r}")
            continue
        try:
            wheel = WheelName.parse(entry[len("./wheels/") :])
        except ValueError as ex:
            problems.append(str(ex))
            continue
        if wheel.distribution in never:
            problems.append(f"wheels: {entry!r} must never be bundled (Blender ships its own)")
        elif wheel.distribution not in allowed_versions:
            problems.append(f"wheels: {entry!r} is not a pinned distribution ({sorted(PINS)})")
        elif wheel.version != allowed_versions[wheel.distribution]:
            problems.append(
                f"wheels: {entry!r} has version {wheel.version}, "
                f"the pin is {allowed_versions[wheel.distribution]}"
            )
        parsed.append(wheel)

    used: set[str] = set()
    for dist, version, python, platform in required_slots():
        matches = [
            w.filename
            for w in parsed
            if w.distribution == dist
            and w.version == version
            and w.supports_python(python)
            and w.supports_platform(platform)
        ]
        if len(matches) != 1:
            problems.append(
                f"wheels: expected exactly one wheel of {dist}=={version} for Python {python} "
                f"on {platform}, found {matches or 'none'}"
            )
        used.update(matches)
    for wheel in parsed:
        if wheel.filename not in used and wheel.distribution in allowed_versions:
            problems.append(f"wheels: ./wheels/{wheel.filename} serves no (python, platform) pair")
    return problems


def check_files_present(wheels: list[str], repo_root: Path = REPO_ROOT) -> list[str]:
    missing = [entry for entry in wheels if not (repo_root / entry).is_file()]
    if missing:
        return [
            f"wheels: {len(missing)} listed wheel(s) missing on disk, run `make wheels`: "
            + ", ".join(missing)
        ]
    return []


def download(dest: Path) -> None:
    """pip-download every pin for every (python, platform) into ``dest``, skipping files there."""
    dest.mkdir(parents=True, exist_ok=True)
    for platform, platform_tags in PLATFORM_TAGS.items():
        pins = {**PINS, **PLATFORM_ONLY_PINS.get(platform, {})}
        for python in PYTHON_VERSIONS:
            command = [
                sys.executable,
                "-m",
                "pip",
                "download",
                "--quiet",
                "--disable-pip-version-check",
                "--only-binary=:all:",
                "--no-deps",
                "--implementation",
                "cp",
                "--python-version",
                python,
                *(arg for tag in platform_tags for arg in ("--platform", tag)),
                "--dest",
                str(dest),
                *(f"{dist}=={version}" for dist, version in pins.items()),
            ]
            print(f"fetch_wheels: Python {python}, {platform}", flush=True)
            subprocess.run(command, check=True)


def wheels_on_disk_for_pins(wheels_dir: Path) -> list[str]:
    """The files in ``wheels_dir`` that fill some slot of `required_slots`, as manifest entries."""
    selected = []
    slots = required_slots()
    for path in sorted(wheels_dir.glob("*.whl")):
        wheel = WheelName.parse(path.name)
        if any(
            wheel.distribution == dist
            and wheel.version == version
            and wheel.supports_python(python)
            and wheel.supports_platform(platform)
            for dist, version, python, platform in slots
        ):
            selected.append(f"./wheels/{path.name}")
    return selected


_WHEELS_BLOCK = re.compile(r"^wheels\s*=\s*\[[^\]]*\]\n", re.MULTILINE)


def manifest_text_with_wheels(text: str, wheels: list[str] | None) -> str:
    """Manifest text with its top-level ``wheels = [...]`` block replaced, or removed (None)."""
    if len(_WHEELS_BLOCK.findall(text)) != 1:
        raise ValueError("manifest: expected exactly one top-level 'wheels = [...]' block")
    if wheels is None:
        block = ""
    else:
        block = "wheels = [\n" + "".join(f'  "{entry}",\n' for entry in sorted(wheels)) + "]\n"
    return _WHEELS_BLOCK.sub(lambda _: block, text)


def write_manifest_wheels(wheels: list[str], manifest_path: Path = MANIFEST_PATH) -> None:
    """Rewrite the manifest's ``wheels = [...]`` block, one entry per line, sorted."""
    text = manifest_path.read_text(encoding="utf-8")
    manifest_path.write_text(manifest_text_with_wheels(text, wheels), encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--check",
        action="store_true",
        help="do not download; check the manifest against the pins and the disk",
    )
    mode.add_argument(
        "--write-manifest",
        action="store_true",
        help="download, then rewrite the manifest's wheels list from wheels/",
    )
    args = parser.parse_args(argv)

    if not args.check:
        download(WHEELS_DIR)
    if args.write_manifest:
        write_manifest_wheels(wheels_on_disk_for_pins(WHEELS_DIR))

    wheels = read_manifest_wheels()
    problems = check_wheel_list(wheels) + check_files_present(wheels)
    on_disk = {f"./wheels/{path.name}" for path in WHEELS_DIR.glob("*.whl")}
    extra = sorted(on_disk - set(wheels))
    for entry in extra:
        print(f"fetch_wheels: note: {entry} is not in the manifest and will not be bundled")
    for problem in problems:
        print(f"fetch_wheels: {problem}", file=sys.stderr)
    if problems:
        print(
            "fetch_wheels: to take the downloaded files as the list, run "
            "`python tools/fetch_wheels.py --write-manifest`",
            file=sys.stderr,
        )
        return 1
    print(f"fetch_wheels: manifest lists {len(wheels)} wheels, all pinned and present")
    return 0


if __name__ == "__main__":
    sys.exit(main())
