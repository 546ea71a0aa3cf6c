"""ycb_grasp.tools.download and ``ycb-grasp download-assets`` against a loopback HTTP server.

The server serves archives the tests build from ``../shared/ycb`` in the official layout
(``<name>/google_16k/...``), honours ``Range`` requests, logs every request, and can cut a
response short or serve a queue of different bodies for one path.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import stat
import subprocess
import sys
import tarfile
import threading
import zipfile
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pytest

from ycb_grasp.bop.models import write_bop_models
from ycb_grasp.cli import main
from ycb_grasp.tools import download
from ycb_grasp.tools.download import (
    AssetDownloadError,
    CorruptArchiveError,
    UnsafeArchiveError,
    download_assets,
    safe_extract,
)
from ycb_grasp.sim.objects import load_model

OBJECTS = ("061_foam_brick", "036_wood_block")


class Server:
    """Loopback HTTP file server with Range support, a request log and failure injection."""

    def __init__(self) -> None:
        self.files: dict[str, list[bytes]] = {}  # path -> bodies; the last one repeats
        self.cut_short: dict[str, int] = {}  # path -> bytes sent before closing (once)
        self.log: list[tuple[str, str | None]] = []  # (path, Range header)
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:  # noqa: N802 (http.server API)
                server.log.append((self.path, self.headers.get("Range")))
                bodies = server.files.get(self.path)
                if not bodies:
                    self.send_error(404)
                    return
                body = bodies.pop(0) if len(bodies) > 1 else bodies[0]
                start = 0
                match = re.fullmatch(r"bytes=(\d+)-", self.headers.get("Range") or "")
                if match:
                    start = int(match.group(1))
                    if start >= len(body):
                        self.send_response(416)
                        self.send_header("Content-Range", f"bytes */{len(body)}")
                        self.send_header("Content-Length", "0")
                        self.end_headers()
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(body) - 1}/{len(body)}")
                else:
                    self.send_response(200)
                part = body[start:]
                self.send_header("Content-Length", str(len(part)))
                self.end_headers()
                limit = server.cut_short.pop(self.path, None)
                self.wfile.write(part if limit is None else part[:limit])

            def log_message(self, *args) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        self.thread = threading.Thread(target=self.httpd.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def serve(self, path: str, *bodies: bytes) -> None:
        self.files[path] = list(bodies)

    def gets(self, path: str) -> list[str | None]:
        """Range headers of the requests made for ``path``."""
        return [rng for p, rng in self.log if p == path]

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


def _official_archive(ycb_root: Path, name: str) -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        tar.add(ycb_root / name / "google_16k", arcname=f"{name}/google_16k")
    return buf.getvalue()


@pytest.fixture(scope="module")
def archives(ycb_root) -> dict[str, bytes]:
    return {name: _official_archive(ycb_root, name) for name in OBJECTS}


@pytest.fixture
def server(archives):
    srv = Server()
    for name, data in archives.items():
        srv.serve(f"/google/{name}_google_16k.tgz", data)
    yield srv
    srv.close()


def _path(name: str) -> str:
    return f"/google/{name}_google_16k.tgz"


def _assert_clean(dest: Path) -> None:
    """No temp folders, part files or leftover archives."""
    assert not list(dest.glob(".unpack-*"))
    assert not (dest / download.DOWNLOADS_SUBDIR).exists() or not any((dest / download.DOWNLOADS_SUBDIR).iterdir())


def test_download_unpack_load_and_skip_when_present(server, ycb_root, tmp_path):
    dest = tmp_path / "models"
    report = download_assets(list(OBJECTS), dest=dest, base_url=f"{server.url}/google/", progressbar=False)
    assert report.status == {n: "downloaded" for n in OBJECTS} and report.root == dest
    for name in OBJECTS:
        got, ref = load_model(name, root=dest), load_model(name, root=ycb_root)
        assert got.layout == "ycb" and got.mesh_path == dest / name / "google_16k" / "textured.obj"
        np.testing.assert_array_equal(got.vertices, ref.vertices)
        assert got.texture_path.read_bytes() == ref.texture_path.read_bytes()
        assert server.gets(_path(name)) == [None]
    _assert_clean(dest)
    again = download_assets(["foam_brick", 16], dest=dest, base_url=f"{server.url}/google", progressbar=False)
    assert set(again.status.values()) == {"already-present"}
    assert len(server.log) == 2  # nothing fetched the second time


def test_base_url_from_environment(server, tmp_path, monkeypatch):
    monkeypatch.setenv(download.BASE_URL_ENV, f"{server.url}/google")
    assert download.resolve_base_url() == f"{server.url}/google"
    assert download.resolve_base_url("http://elsewhere/x/") == "http://elsewhere/x"
    download_assets(["foam_brick"], dest=tmp_path, progressbar=False)
    assert server.gets(_path("061_foam_brick")) == [None]
    monkeypatch.delenv(download.BASE_URL_ENV)
    assert download.resolve_base_url() == download.OFFICIAL_BASE_URL


def test_broken_transfer_is_resumed_with_range(server, archives, tmp_path):
    half = len(archives["061_foam_brick"]) // 2
    server.cut_short[_path("061_foam_brick")] = half
    download_assets(["foam_brick"], dest=tmp_path, base_url=f"{server.url}/google", progressbar=False)
    first, resumed = server.gets(_path("061_foam_brick"))
    assert first is None
    offset = int(re.fullmatch(r"bytes=(\d+)-", resumed).group(1))  # what had reached the part file
    assert 0 < offset <= half
    assert load_model(21, root=tmp_path).layout == "ycb"
    _assert_clean(tmp_path)


def test_partial_file_from_an_earlier_run_is_resumed(server, archives, ycb_root, tmp_path):
    data = archives["036_wood_block"]
    downloads = tmp_path / download.DOWNLOADS_SUBDIR
    downloads.mkdir()
    (downloads / "036_wood_block_google_16k.tgz.part").write_bytes(data[:1000])
    download_assets(["wood_block"], dest=tmp_path, base_url=server.url + "/google", progressbar=False)
    assert server.gets(_path("036_wood_block")) == ["bytes=1000-"]
    obj = tmp_path / "036_wood_block" / "google_16k" / "textured.obj"
    assert obj.read_bytes() == (ycb_root / "036_wood_block" / "google_16k" / "textured.obj").read_bytes()


def test_complete_part_file_is_used_after_416(server, archives, tmp_path):
    downloads = tmp_path / download.DOWNLOADS_SUBDIR
    downloads.mkdir()
    (downloads / "061_foam_brick_google_16k.tgz.part").write_bytes(archives["061_foam_brick"])
    download_assets(["foam_brick"], dest=tmp_path, base_url=server.url + "/google", progressbar=False)
    assert server.gets(_path("061_foam_brick")) == [f"bytes={len(archives['061_foam_brick'])}-"]
    assert load_model(21, root=tmp_path).layout == "ycb"


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_corrupt_archive_is_retried_once_then_reported(server, archives, tmp_path, damage):
    good = archives["061_foam_brick"]
    bad = good[: len(good) * 2 // 3] if damage == "truncated" else bytes(np.random.default_rng(0).integers(0, 256, 5000,
                                                                                                          np.uint8))
    server.serve(_path("061_foam_brick"), bad)
    with pytest.raises(CorruptArchiveError, match=r"061_foam_brick_google_16k.tgz gave a corrupt archive 2 times"):
        download_assets(["foam_brick"], dest=tmp_path, base_url=server.url + "/google", progressbar=False)
    assert server.gets(_path("061_foam_brick")) == [None, None]
    assert not (tmp_path / "061_foam_brick").exists()
    _assert_clean(tmp_path)


def test_corrupt_archive_followed_by_a_good_one_succeeds(server, archives, tmp_path):
    good = archives["061_foam_brick"]
    server.serve(_path("061_foam_brick"), good[: len(good) // 2], good)
    download_assets(["foam_brick"], dest=tmp_path, base_url=server.url + "/google", progressbar=False)
    assert server.gets(_path("061_foam_brick")) == [None, None]
    assert load_model(21, root=tmp_path).layout == "ycb"


def test_hash_registry(server, archives, tmp_path):
    digest = hashlib.sha256(archives["061_foam_brick"]).hexdigest()
    registry = tmp_path / "hashes.json"
    registry.write_text(json.dumps({"061_foam_brick_google_16k.tgz": "0" * 64}))
    with pytest.raises(CorruptArchiveError, match="gave a corrupt archive 2 times"):
        download_assets(["foam_brick"], dest=tmp_path / "a", base_url=server.url + "/google", hashes=registry,
                        progressbar=False)
    download_assets(["foam_brick"], dest=tmp_path / "b", base_url=server.url + "/google",
                    hashes={"061_foam_brick_google_16k.tgz": f"sha256:{digest}"}, progressbar=False)
    assert load_model(21, root=tmp_path / "b").layout == "ycb"
    with pytest.raises(ValueError, match="expected 'sha256:<64 hex digits>'"):
        download_assets(["foam_brick"], dest=tmp_path / "c", hashes={"x.tgz": "md5:abc"})


def test_http_error_is_reported_without_retrying(server, tmp_path):
    with pytest.raises(AssetDownloadError, match=r"HTTP 404.*check the base URL"):
        download_assets(["mug"], dest=tmp_path, base_url=server.url + "/google", progressbar=False)
    assert server.gets(_path("025_mug")) == [None]


def _tar(members: list[tarfile.TarInfo], payload: bytes = b"x") -> bytes:
    buf = io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as tar:
        for info in members:
            tar.addfile(info, io.BytesIO(payload) if info.isfile() else None)
    return buf.getvalue()


def _member(name: str, kind: bytes = tarfile.REGTYPE, target: str = "") -> tarfile.TarInfo:
    info = tarfile.TarInfo(name)
    info.type, info.linkname, info.size = kind, target, 1 if kind == tarfile.REGTYPE else 0
    return info


@pytest.mark.parametrize("member, message", [
    (_member("061_foam_brick/../../evil.txt"), "outside the target folder"),
    (_member("/tmp/evil.txt"), "outside the target folder"),
    (_member("061_foam_brick/google_16k/textured.obj", tarfile.SYMTYPE, "/etc/passwd"), "is a link"),
    (_member("061_foam_brick/google_16k/link", tarfile.LNKTYPE, "061_foam_brick/a"), "is a link"),
    (_member("061_foam_brick/dev", tarfile.CHRTYPE), "is a special file"),
])
def test_unsafe_tar_members_are_refused(server, tmp_path, member, message):
    server.serve(_path("061_foam_brick"), _tar([_member("061_foam_brick/a"), member]))
    dest = tmp_path / "dest"
    with pytest.raises(UnsafeArchiveError, match=message):
        download_assets(["foam_brick"], dest=dest, base_url=server.url + "/google", progressbar=False)
    assert server.gets(_path("061_foam_brick")) == [None]  # unsafe: not retried
    assert not (tmp_path / "evil.txt").exists() and not (dest / "061_foam_brick").exists()
    _assert_clean(dest)


def _zip(entries: dict[str, bytes], symlinks: tuple[str, ...] = ()) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in entries.items():
            zf.writestr(name, data)
        for name in symlinks:
            info = zipfile.ZipInfo(name)
            info.create_system = 3
            info.external_attr = (stat.S_IFLNK | 0o777) << 16
            zf.writestr(info, "/etc/passwd")
    return buf.getvalue()


@pytest.mark.parametrize("entries, symlinks, message", [
    ({"models/../../evil.txt": b"x"}, (), "outside the target folder"),
    ({"C:/evil.txt": b"x"}, (), "outside the target folder"),
    ({"models/a.txt": b"x"}, ("models/link",), "is a link"),
])
def test_unsafe_zip_members_are_refused(tmp_path, entries, symlinks, message):
    archive = tmp_path / "bad.zip"
    archive.write_bytes(_zip(entries, symlinks))
    (tmp_path / "out").mkdir()
    with pytest.raises(UnsafeArchiveError, match=message):
        safe_extract(archive, tmp_path / "out")
    assert not (tmp_path / "evil.txt").exists() and not any((tmp_path / "out").iterdir())


@pytest.fixture(scope="module")
def bop_zip(ycb_root, tmp_path_factory) -> bytes:
    """A ycbv_models.zip look-alike: models/ (foam brick only) plus a models_eval/ decoy."""
    folder = write_bop_models(tmp_path_factory.mktemp("bop"), [21], root=ycb_root, symmetries=False,
                              progressbar=False)
    entries = {f"models/{p.name}": p.read_bytes() for p in folder.iterdir()}
    entries["models_eval/models_info.json"] = b"{}"
    return _zip(entries)


def test_bop_archive_from_path_and_missing_objects_from_base_url(server, bop_zip, tmp_path):
    archive = tmp_path / "ycbv_models.zip"
    archive.write_bytes(bop_zip)
    dest = tmp_path / "dest"
    report = download_assets(["foam_brick", "wood_block"], dest=dest, base_url=server.url + "/google",
                             bop_archive=archive, progressbar=False)
    assert report.status == {"061_foam_brick": "bop-archive", "036_wood_block": "downloaded"}
    assert load_model(21, root=dest).layout == "bop" and load_model(16, root=dest).layout == "ycb"
    assert not (dest / "models_eval").exists()
    assert server.gets(_path("061_foam_brick")) == []
    _assert_clean(dest)


def test_bop_archive_from_url(server, bop_zip, tmp_path):
    server.serve("/bop/ycbv_models.zip", bop_zip)
    report = download_assets(["foam_brick"], dest=tmp_path, bop_archive=server.url + "/bop/ycbv_models.zip",
                             progressbar=False)
    assert report.status == {"061_foam_brick": "bop-archive"}
    assert load_model(21, root=tmp_path).mesh_path == tmp_path / "models" / "obj_000021.ply"


def test_bop_archive_errors(tmp_path):
    with pytest.raises(AssetDownloadError, match="does not exist; pass a path or an http"):
        download_assets(["foam_brick"], dest=tmp_path, bop_archive=tmp_path / "nope.zip")
    not_bop = tmp_path / "other.zip"
    not_bop.write_bytes(_zip({"readme.txt": b"hi"}))
    with pytest.raises(CorruptArchiveError, match="no models/ folder with models_info.json"):
        download_assets(["foam_brick"], dest=tmp_path / "d", bop_archive=not_bop)
    assert not list((tmp_path / "d").glob(".unpack-*"))


def test_cli_download_assets_end_to_end(server, tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("YCB_GRASP_MODELS")
    dest = tmp_path / "cli"
    code = main(["download-assets", "--base-url", f"{server.url}/google", "--dir", str(dest),
                 "--objects", "foam_brick", "16", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0
    assert f"2 objects in {dest}: 2 downloaded" in out and "YCB_GRASP_MODELS=" in out
    assert load_model("foam_brick", root=dest).layout == "ycb" and load_model(16, root=dest).layout == "ycb"


@pytest.mark.parametrize("args, message", [
    (["--objects", "teapot"], "unknown YCB-Video object 'teapot'"),
    (["--objects", "mug"], "HTTP 404"),
])
def test_cli_user_errors_are_one_line_exit_2(server, tmp_path, args, message):
    proc = subprocess.run(
        [sys.executable, "-m", "ycb_grasp.cli", "download-assets", "--dir", str(tmp_path),
         "--base-url", f"{server.url}/google", "--no-progress", *args],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert lines[-1].startswith("ycb-grasp: error: ") and message in lines[-1]
    assert "Traceback" not in proc.stderr
