"""Tests for avlib.sim.ycb_fetch: URL building, download via file:// or an injected opener, safe unpacking."""
from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import pytest

from avlib.sim import ycb_fetch as Y

OBJ_TEXT = b"v 0 0 0\nv 0.01 0 0\nv 0 0.01 0\nv 0 0 0.01\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n"


def _add(tar: tarfile.TarFile, name: str, data: bytes = b"", kind: bytes = tarfile.REGTYPE, link: str = "") -> None:
    info = tarfile.TarInfo(name)
    info.type = kind
    if kind == tarfile.REGTYPE:
        info.size = len(data)
        tar.addfile(info, io.BytesIO(data))
    else:
        info.linkname = link
        tar.addfile(info)


def _tgz_bytes(object_id: str, extra: list[tuple] = (), with_obj: bool = True) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        if with_obj:
            _add(tar, f"{object_id}/google_16k/textured.obj", OBJ_TEXT)
        _add(tar, f"{object_id}/google_16k/textured.mtl", b"newmtl material_0\n")
        _add(tar, f"{object_id}/google_16k/nontextured.ply", b"ply\n")
        _add(tar, f"{object_id}/poisson/other.txt", b"not part of google_16k\n")
        for args in extra:
            _add(tar, *args)
    return buf.getvalue()


def _serve(base: Path, object_id: str, data: bytes) -> str:
    """Place an archive where tgz_url expects it under `base`; return the file:// base URL."""
    url = Y.tgz_url(object_id, base_url=base.as_uri() + "/")
    path = Path(base, "google", f"{object_id}_google_16k.tgz")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)
    assert url == path.as_uri()
    return base.as_uri() + "/"


def test_tgz_url_google_and_berkeley():
    base = Y.YCB_BASE_URL
    assert base == "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/"
    assert Y.tgz_url("025_mug") == base + "google/025_mug_google_16k.tgz"
    assert Y.tgz_url("025_mug", "google_64k") == base + "google/025_mug_google_64k.tgz"
    assert Y.tgz_url("025_mug", "berkeley_rgbd") == base + "berkeley/025_mug/025_mug_berkeley_rgbd.tgz"
    assert Y.tgz_url("025_mug", "berkeley_rgb_highres") == base + "berkeley/025_mug/025_mug_berkeley_rgb_highres.tgz"
    assert Y.tgz_url("025_mug", "berkeley_processed") == base + "berkeley/025_mug/025_mug_berkeley_meshes.tgz"
    assert Y.tgz_url("013_apple", base_url="http://mirror/ycb") == "http://mirror/ycb/google/013_apple_google_16k.tgz"
    assert Y.objects_url("http://mirror/ycb") == "http://mirror/ycb/objects.json"


@pytest.mark.parametrize("bad", ["", " 025_mug", "../025_mug", "a/b", ".."])
def test_tgz_url_rejects_bad_ids(bad):
    with pytest.raises(ValueError, match="025_mug"):
        Y.tgz_url(bad)


def test_tgz_url_rejects_unknown_type():
    with pytest.raises(ValueError, match="google_16k"):
        Y.tgz_url("025_mug", "google_1k")


def test_paper_objects():
    assert len(Y.PAPER_OBJECTS) == 13 == len(set(Y.PAPER_OBJECTS))
    assert "057_racquetball" in Y.PAPER_OBJECTS and "072-a_toy_airplane" in Y.PAPER_OBJECTS


def test_fetch_via_file_url_and_skip_when_present(tmp_path):
    base = _serve(tmp_path / "site", "025_mug", _tgz_bytes("025_mug"))
    root = tmp_path / "ycb"
    folders = Y.fetch_ycb(["025_mug"], root, base_url=base, progress=True)
    assert folders == [root / "025_mug"]
    g = root / "025_mug" / "google_16k"
    assert (g / "textured.obj").read_bytes() == OBJ_TEXT
    assert (g / "textured.mtl").is_file() and (g / "nontextured.ply").is_file()
    assert not (root / "025_mug" / "poisson").exists()  # only <id>/google_16k is kept
    assert sorted(p.name for p in root.iterdir()) == ["025_mug"]  # no temp files left behind
    import trimesh

    assert len(trimesh.load(g / "textured.obj", force="mesh").faces) == 4

    opened: list[str] = []

    def counting_opener(url):
        opened.append(url)
        raise AssertionError("should not download an object that is present")

    mtime = (g / "textured.obj").stat().st_mtime_ns
    assert Y.fetch_ycb(["025_mug"], root, base_url=base, opener=counting_opener, progress=False) == folders
    assert opened == []
    assert (g / "textured.obj").stat().st_mtime_ns == mtime


def test_fetch_with_injected_opener_several_objects(tmp_path):
    archives = {Y.tgz_url(i, base_url="http://example.invalid/"): _tgz_bytes(i) for i in ("013_apple", "024_bowl")}
    opened: list[str] = []

    def opener(url):
        opened.append(url)
        return io.BytesIO(archives[url])

    root = tmp_path / "ycb"
    out = Y.fetch_ycb(["013_apple", "024_bowl", "013_apple"], root, base_url="http://example.invalid/",
                      opener=opener, progress=False)
    assert out == [root / "013_apple", root / "024_bowl"]
    assert opened == list(archives)
    assert all((f / "google_16k" / "textured.obj").read_bytes() == OBJ_TEXT for f in out)


def test_partial_folder_is_replaced(tmp_path):
    root = tmp_path / "ycb"
    partial = root / "025_mug" / "google_16k"
    partial.mkdir(parents=True)
    (partial / "junk.tmp").write_text("half a download")
    base = _serve(tmp_path / "site", "025_mug", _tgz_bytes("025_mug"))
    Y.fetch_ycb(["025_mug"], root, base_url=base, progress=False)
    assert (partial / "textured.obj").is_file()
    assert not (partial / "junk.tmp").exists()


@pytest.mark.parametrize(
    "member, reason",
    [
        (("../evil", b"x"), "'..'"),
        (("025_mug/google_16k/../../../evil", b"x"), "'..'"),
        (("/tmp/avlib_evil_abs", b"x"), "absolute"),
        (("025_mug/google_16k/link", b"", tarfile.SYMTYPE, "../../../evil"), "outside"),
        (("025_mug/google_16k/abs_link", b"", tarfile.SYMTYPE, "/etc/passwd"), "absolute"),
        (("025_mug/google_16k/hard", b"", tarfile.LNKTYPE, "../outside"), "outside"),
    ],
)
def test_malicious_archive_is_rejected(tmp_path, member, reason):
    site = tmp_path / "site"
    base = _serve(site, "025_mug", _tgz_bytes("025_mug", extra=[member]))
    root = tmp_path / "a" / "b" / "ycb"
    with pytest.raises(Y.UnsafeArchiveError, match=reason) as exc:
        Y.fetch_ycb(["025_mug"], root, base_url=base, progress=False)
    assert member[0] in str(exc.value) and "refusing" in str(exc.value)
    assert isinstance(exc.value, RuntimeError)
    assert not (root / "025_mug").exists()  # nothing extracted
    assert sorted(p.name for p in root.iterdir()) == []  # temp files cleaned up
    assert not any(p.name == "evil" for p in tmp_path.rglob("*"))
    assert not Path("/tmp/avlib_evil_abs").exists()


def test_internal_symlink_is_allowed():
    info = tarfile.TarInfo("025_mug/google_16k/alias.obj")
    info.type, info.linkname = tarfile.SYMTYPE, "textured.obj"
    assert Y._unsafe_reason(info) is None
    info.linkname = "../google_16k/textured.obj"
    assert Y._unsafe_reason(info) is None
    info.linkname = "../../../x"
    assert Y._unsafe_reason(info) is not None


def test_unreachable_url_gives_clear_error(tmp_path):
    base = (tmp_path / "no_such_site").as_uri() + "/"
    with pytest.raises(RuntimeError) as exc:
        Y.fetch_ycb(["025_mug"], tmp_path / "ycb", base_url=base, progress=False)
    msg = str(exc.value)
    assert Y.tgz_url("025_mug", base_url=base) in msg
    assert "AVLIB_YCB_ROOT" in msg and "manually" in msg
    assert sorted((tmp_path / "ycb").iterdir()) == []


def test_connection_refused_gives_clear_error(tmp_path):
    base = "http://127.0.0.1:9/data/"  # discard port: nothing listens there
    with pytest.raises(RuntimeError, match=r"http://127\.0\.0\.1:9/data/google/013_apple_google_16k\.tgz.*AVLIB_YCB_ROOT"):
        Y.fetch_ycb(["013_apple"], tmp_path / "ycb", base_url=base, progress=False)


def test_archive_without_mesh_or_not_an_archive(tmp_path):
    base = _serve(tmp_path / "site", "025_mug", _tgz_bytes("025_mug", with_obj=False))
    with pytest.raises(RuntimeError, match="textured.obj"):
        Y.fetch_ycb(["025_mug"], tmp_path / "ycb", base_url=base, progress=False)
    base = _serve(tmp_path / "site2", "025_mug", b"<html>404 not found</html>")
    with pytest.raises(RuntimeError, match="not a readable .tgz"):
        Y.fetch_ycb(["025_mug"], tmp_path / "ycb", base_url=base, progress=False)
    assert not (tmp_path / "ycb" / "025_mug").exists()


def test_bad_arguments(tmp_path):
    with pytest.raises(TypeError, match=r"\['025_mug'\]"):
        Y.fetch_ycb("025_mug", tmp_path)
    with pytest.raises(ValueError, match="google"):
        Y.fetch_ycb(["025_mug"], tmp_path, file_type="berkeley_rgbd")
    with pytest.raises(ValueError, match="025_mug"):
        Y.fetch_ycb(["../x"], tmp_path)


def test_list_objects_from_file_url(tmp_path):
    (tmp_path / "objects.json").write_text(json.dumps({"objects": ["025_mug", "013_apple"]}))
    assert Y.list_objects(tmp_path.as_uri()) == ["025_mug", "013_apple"]
    (tmp_path / "objects.json").write_text(json.dumps(["025_mug"]))
    with pytest.raises(RuntimeError, match="objects"):
        Y.list_objects(tmp_path.as_uri())
