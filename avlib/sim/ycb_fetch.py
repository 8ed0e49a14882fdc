"""Download YCB object meshes from the official YCB site (for users who are online).

Uses the layout of the official `ycb_downloader.py`: object list `<base>objects.json`, google mesh archives
`<base>google/<id>_<type>.tgz` (unpacking to `<id>/<type>/textured.obj`, ...), berkeley archives under
`<base>berkeley/<id>/`. The result is a YCB root with the layout `<root>/<id>/google_16k/textured.obj`, which
is what `AVLIB_YCB_ROOT` must point at.
"""
from __future__ import annotations

import json
import os
import shutil
import tarfile
import tempfile
import urllib.request
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import BinaryIO, Callable, Sequence

YCB_BASE_URL = "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/"

#: The 12 benchmark objects of the paper, plus 057_racquetball.
PAPER_OBJECTS: tuple[str, ...] = (
    "003_cracker_box", "005_tomato_soup_can", "006_mustard_bottle", "008_pudding_box",
    "010_potted_meat_can", "013_apple", "021_bleach_cleanser", "024_bowl", "025_mug", "035_power_drill",
    "055_baseball", "072-a_toy_airplane", "057_racquetball",
)

GOOGLE_TYPES = ("google_16k", "google_64k", "google_512k")
BERKELEY_TYPES = ("berkeley_rgbd", "berkeley_rgb_highres", "berkeley_processed")
FILE_TYPES = GOOGLE_TYPES + BERKELEY_TYPES

_CHUNK = 1 << 16
_TIMEOUT_S = 60.0


class UnsafeArchiveError(RuntimeError):
    """An archive member would be written outside the extraction folder (absolute path, '..', bad link)."""


def _manual_hint(file_type: str) -> str:
    return (
        f"You can instead download the YCB '{file_type}' archives manually from {YCB_BASE_URL} "
        f"(or http://ycbbenchmarks.com), unpack them into one folder so that it holds "
        f"<id>/{file_type}/textured.obj, and set the environment variable AVLIB_YCB_ROOT to that folder."
    )


def _check_id(object_id: str) -> None:
    if not isinstance(object_id, str) or not object_id.strip():
        raise ValueError(f"YCB object id must be a non-empty string such as '025_mug', got {object_id!r}")
    if object_id != object_id.strip() or "/" in object_id or "\\" in object_id or object_id in (".", ".."):
        raise ValueError(
            f"invalid YCB object id {object_id!r}: use a folder name of the YCB set such as '025_mug' "
            "(no slashes or surrounding spaces)"
        )


def tgz_url(object_id: str, file_type: str = "google_16k", base_url: str = YCB_BASE_URL) -> str:
    """URL of the .tgz archive of `object_id` for `file_type` (as in the official ycb_downloader.py)."""
    _check_id(object_id)
    if file_type not in FILE_TYPES:
        raise ValueError(f"unknown YCB file type {file_type!r}; choose one of {', '.join(FILE_TYPES)}")
    base = base_url if base_url.endswith("/") else base_url + "/"
    if file_type in ("berkeley_rgbd", "berkeley_rgb_highres"):
        return f"{base}berkeley/{object_id}/{object_id}_{file_type}.tgz"
    if file_type == "berkeley_processed":
        return f"{base}berkeley/{object_id}/{object_id}_berkeley_meshes.tgz"
    return f"{base}google/{object_id}_{file_type}.tgz"


def objects_url(base_url: str = YCB_BASE_URL) -> str:
    """URL of the JSON object list `{"objects": [ids...]}`."""
    return (base_url if base_url.endswith("/") else base_url + "/") + "objects.json"


def _open(url: str, opener: Callable[[str], BinaryIO] | None, file_type: str) -> BinaryIO:
    try:
        if opener is not None:
            return opener(url)
        return urllib.request.urlopen(url, timeout=_TIMEOUT_S)
    except Exception as e:  # URLError, HTTPError, OSError, ValueError (bad scheme), socket timeout...
        raise RuntimeError(f"could not download {url}: {e}. {_manual_hint(file_type)}") from e


def list_objects(base_url: str = YCB_BASE_URL, opener: Callable[[str], BinaryIO] | None = None) -> list[str]:
    """The object ids listed in `<base_url>objects.json`."""
    url = objects_url(base_url)
    stream = _open(url, opener, "google_16k")
    try:
        data = json.loads(stream.read().decode("utf-8"))
    except (ValueError, OSError) as e:
        raise RuntimeError(f"could not read the YCB object list {url}: {e}") from e
    finally:
        stream.close()
    if not isinstance(data, dict) or not isinstance(data.get("objects"), list):
        raise RuntimeError(f"unexpected content in {url}: expected a JSON object {{'objects': [ids...]}}")
    return [str(o) for o in data["objects"]]


def _download(url: str, dest: Path, opener, file_type: str, progress: bool, label: str) -> None:
    """Stream `url` into the file `dest`."""
    stream = _open(url, opener, file_type)
    try:
        headers = getattr(stream, "headers", None)
        length = headers.get("Content-Length") if headers is not None else None
        total = int(length) if length and str(length).isdigit() else None
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=total, unit="B", unit_scale=True, unit_divisor=1024, desc=label, leave=False)
        try:
            with open(dest, "wb") as f:
                while True:
                    chunk = stream.read(_CHUNK)
                    if not chunk:
                        break
                    f.write(chunk)
                    if bar is not None:
                        bar.update(len(chunk))
        except OSError as e:
            raise RuntimeError(f"download of {url} failed while reading: {e}. {_manual_hint(file_type)}") from e
        finally:
            if bar is not None:
                bar.close()
    finally:
        stream.close()


def _unsafe_reason(member: tarfile.TarInfo) -> str | None:
    """Why extracting `member` could write outside the target folder, or None if it is safe."""
    name = member.name
    if not name or PurePosixPath(name).is_absolute() or PureWindowsPath(name).is_absolute() or name.startswith("\\"):
        return "absolute path"
    if PureWindowsPath(name).drive:
        return "drive letter"
    parts = PurePosixPath(name.replace("\\", "/")).parts
    if ".." in parts:
        return "'..' component"
    if member.issym() or member.islnk():
        target = member.linkname.replace("\\", "/")
        if not target or PurePosixPath(target).is_absolute() or PureWindowsPath(target).drive:
            return f"link to absolute path {member.linkname!r}"
        # symlinks resolve relative to the member's folder, hard links relative to the archive root
        base = list(parts[:-1]) if member.issym() else []
        depth = len(base)
        for comp in PurePosixPath(target).parts:
            if comp == "..":
                depth -= 1
                if depth < 0:
                    return f"link pointing outside the archive ({member.linkname!r})"
            elif comp != ".":
                depth += 1
        return None
    if not (member.isfile() or member.isdir()):
        return "device, fifo or other special file"
    return None


def _extract(archive: Path, object_id: str, file_type: str, root: Path, url: str) -> None:
    """Safely unpack `<object_id>/<file_type>/...` from `archive` into `root` (replacing a partial folder)."""
    prefix = PurePosixPath(object_id, file_type)
    try:
        tar = tarfile.open(archive, mode="r:*")
    except (tarfile.TarError, OSError) as e:
        raise RuntimeError(f"{url} is not a readable .tgz archive ({e}); delete it or download it manually") from e
    with tar, tempfile.TemporaryDirectory(prefix=f".{object_id}.", dir=root) as tmp:
        members = tar.getmembers()
        for m in members:
            reason = _unsafe_reason(m)
            if reason is not None:
                raise UnsafeArchiveError(
                    f"refusing to unpack {url}: member {m.name!r} is unsafe ({reason}); "
                    "the archive may be corrupted or tampered with. Nothing was extracted."
                )
        keep = [m for m in members if PurePosixPath(m.name.replace("\\", "/")).parts[:2] == prefix.parts]
        if not any(PurePosixPath(m.name).parts[2:] == ("textured.obj",) and m.isfile() for m in keep):
            raise RuntimeError(
                f"{url} does not contain {prefix}/textured.obj; it is not a YCB {file_type} archive. "
                + _manual_hint(file_type)
            )
        kwargs = {"filter": "data"} if hasattr(tarfile, "data_filter") else {}
        tar.extractall(tmp, members=keep, **kwargs)
        target = root / object_id / file_type
        target.parent.mkdir(parents=True, exist_ok=True)
        if (target / "textured.obj").is_file():  # another process finished first
            return
        if target.exists():  # a partial earlier attempt (textured.obj missing)
            shutil.rmtree(target, ignore_errors=True)
        try:
            os.replace(Path(tmp, object_id, file_type), target)
        except OSError:
            if not (target / "textured.obj").is_file():
                raise


def fetch_ycb(
    objects: Sequence[str],
    root: Path,
    base_url: str = YCB_BASE_URL,
    file_type: str = "google_16k",
    opener: Callable[[str], BinaryIO] | None = None,
    progress: bool = True,
) -> list[Path]:
    """Download and unpack YCB google mesh archives into `root` (layout `<root>/<id>/<file_type>/...`).

    Objects whose `<root>/<id>/<file_type>/textured.obj` already exists are skipped. `opener(url)` returns a
    readable binary stream (default: urllib.request.urlopen, so http(s):// and file:// URLs work). Archives
    with absolute paths, '..' components or links pointing outside are rejected (UnsafeArchiveError). Returns
    the object folders `<root>/<id>` in the order given. Download failures raise RuntimeError naming the URL.
    """
    if isinstance(objects, (str, bytes)):
        raise TypeError(f"objects must be a list of YCB ids, not a single string: use [{objects!r}]")
    if file_type not in GOOGLE_TYPES:
        raise ValueError(
            f"fetch_ycb unpacks google mesh archives only ({', '.join(GOOGLE_TYPES)}), got {file_type!r}; "
            "use tgz_url() to get the URL of other archive types"
        )
    ids = list(dict.fromkeys(objects))
    for object_id in ids:
        _check_id(object_id)
    root = Path(root).expanduser()
    root.mkdir(parents=True, exist_ok=True)
    folders = []
    for object_id in ids:
        folder = root / object_id
        folders.append(folder)
        if (folder / file_type / "textured.obj").is_file():
            continue
        url = tgz_url(object_id, file_type, base_url)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{object_id}_{file_type}.", suffix=".tgz.part", dir=root)
        os.close(fd)
        tmp = Path(tmp_name)
        try:
            _download(url, tmp, opener, file_type, progress, object_id)
            _extract(tmp, object_id, file_type, root, url)
        finally:
            tmp.unlink(missing_ok=True)
    return folders
