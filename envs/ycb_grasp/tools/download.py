"""Fetch and unpack the YCB-Video object models into the folder the object library reads.

Sources
-------
* The official YCB ``google_16k`` archives, one per object:
  ``{base_url}/{name}_google_16k.tgz`` (the URL pattern of the YCB benchmark's own
  downloader), each unpacking to ``<name>/google_16k/{textured.obj, textured.mtl,
  texture_map.png, ...}``. ``base_url`` is, in order: the argument, ``$YCB_GRASP_BASE_URL``,
  :data:`OFFICIAL_BASE_URL`.
* Optionally a BOP ``ycbv_models.zip`` (local path or URL; :data:`BOP_MODELS_URL` is the
  BOP release's), whose ``models/`` folder (``obj_0000NN.ply`` in mm, ``.png`` textures,
  ``models_info.json``) is installed as ``<dest>/models``. Objects still missing afterwards
  are fetched from ``base_url``.

Everything goes to ``dest`` (default ``$YCB_GRASP_MODELS`` if set, else
:func:`ycb_grasp.sim.objects.default_cache_dir`); objects
already present there in either layout are skipped, so running twice downloads nothing.

Integrity
---------
* The byte count must match the server's ``Content-Length`` / ``Content-Range``.
* If a sha256 is known for the archive's file name (``hashes``: a mapping or a JSON file
  ``{"025_mug_google_16k.tgz": "sha256:..."}``), pooch checks it. The YCB site publishes
  no checksums and none was found for ``ycbv_models.zip``, so the project ships none.
* The archive must open and unpack completely (a truncated gzip stream or a bad zip CRC
  fails) and hold the expected files. A corrupt archive is deleted and fetched once more;
  a second failure raises :class:`CorruptArchiveError` naming the URL.

Resume
------
Transfers go to ``<dest>/.downloads/<file>.part``. A broken transfer leaves the part file,
and the next attempt (in the same run, up to :data:`MAX_TRANSFERS` per archive, or a later
run) asks for the rest with an HTTP ``Range`` request.

Safety
------
Archives are unpacked into a temporary folder inside ``dest`` and moved into place with one
rename. Members with absolute paths, ``..`` components, symbolic or hard links, or device
and FIFO entries are refused (:class:`UnsafeArchiveError`); tar members additionally pass
through tarfile's ``"data"`` filter where Python provides it (3.11.4+, 3.10.12+).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import stat
import tarfile
import tempfile
import zipfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import pooch
import requests
import urllib3
from tqdm.auto import tqdm

from ycb_grasp.sim import objects as catalog

OFFICIAL_BASE_URL = "http://ycb-benchmarks.s3-website-us-east-1.amazonaws.com/data/google"
BOP_MODELS_URL = "https://huggingface.co/datasets/bop-benchmark/ycbv/resolve/main/ycbv_models.zip"
BASE_URL_ENV = "YCB_GRASP_BASE_URL"
DOWNLOADS_SUBDIR = ".downloads"
MAX_TRANSFERS = 3  # HTTP requests per archive download (the first plus resumed ones)
ARCHIVE_ATTEMPTS = 2  # a corrupt archive is deleted and downloaded once more
TIMEOUT_S = 60.0
_HAS_DATA_FILTER = hasattr(tarfile, "data_filter")
_CONTENT_RANGE = re.compile(r"bytes (\d+)-(\d+)/(\d+|\*)")
_UNSATISFIED_RANGE = re.compile(r"bytes \*/(\d+)")


class AssetDownloadError(OSError):
    """A model archive could not be fetched or installed; the message says which and why."""


class CorruptArchiveError(AssetDownloadError):
    """An archive is truncated, damaged, fails its hash or lacks the expected files."""


class UnsafeArchiveError(AssetDownloadError):
    """An archive member would land outside the target folder or is a link or special file."""


class IncompleteTransferError(requests.exceptions.RequestException):
    """The server sent fewer bytes than it announced; the part file is kept for a resume."""


@dataclass
class DownloadReport:
    """Outcome of :func:`download_assets`.

    Attributes:
        root: the models folder that was filled (pass it as ``root`` to ``load_model``).
        status: object name -> ``"downloaded"``, ``"bop-archive"`` or ``"already-present"``.
    """

    root: Path
    status: dict[str, str] = field(default_factory=dict)

    def summary(self) -> str:
        counts = {s: sum(v == s for v in self.status.values()) for s in sorted(set(self.status.values()))}
        parts = ", ".join(f"{n} {s}" for s, n in counts.items())
        return f"{len(self.status)} objects in {self.root}: {parts}"


class ResumableHTTPDownloader(pooch.HTTPDownloader):
    """A pooch downloader that appends to a persistent part file using HTTP Range requests.

    pooch hands each call a fresh temporary ``output_file``; the bytes go to ``part_path``
    instead, which survives a failed transfer, and the finished part is moved onto
    ``output_file`` for pooch's hash check and final rename.
    """

    def __init__(self, part_path: Path, progressbar: bool = False, chunk_size: int = 1 << 16,
                 timeout: float = TIMEOUT_S) -> None:
        super().__init__(progressbar=progressbar, chunk_size=chunk_size, timeout=timeout)
        self.part_path = Path(part_path)

    def __call__(self, url: str, output_file: str, pooch_obj: pooch.Pooch | None,
                 check_only: bool = False) -> bool | None:
        if check_only:
            return super().__call__(url, output_file, pooch_obj, check_only=True)
        offset = self.part_path.stat().st_size if self.part_path.is_file() else 0
        headers = {"Accept-Encoding": "identity"}
        if offset:
            headers["Range"] = f"bytes={offset}-"
        with requests.get(url, headers=headers, stream=True, timeout=self.kwargs["timeout"]) as resp:
            if resp.status_code == 416 and offset:
                self._finish_unsatisfiable(url, resp, offset, output_file)
                return None
            resp.raise_for_status()
            offset, total = self._resume_point(url, resp, offset)
            with open(self.part_path, "ab" if offset else "wb") as out, tqdm(
                total=total, initial=offset, unit="B", unit_scale=True, desc=self.part_path.stem,
                disable=not self.progressbar, leave=False,
            ) as bar:
                try:  # raw bytes as served: no transparent decompression, so sizes compare exactly
                    for chunk in resp.raw.stream(self.chunk_size, decode_content=False):
                        out.write(chunk)
                        bar.update(len(chunk))
                except urllib3.exceptions.HTTPError as err:
                    raise IncompleteTransferError(f"{url}: transfer broken ({_one_line(err)})") from err
        size = self.part_path.stat().st_size
        if total is not None and size != total:
            raise IncompleteTransferError(f"{url}: received {size} of {total} bytes")
        os.replace(self.part_path, output_file)
        return None

    def _resume_point(self, url: str, resp: requests.Response, offset: int) -> tuple[int, int | None]:
        """(byte offset the body starts at, total file size or None) for a 200/206 answer."""
        if resp.status_code == 206:
            match = _CONTENT_RANGE.fullmatch(resp.headers.get("Content-Range", ""))
            if not match or int(match.group(1)) != offset:
                self.part_path.unlink()
                raise IncompleteTransferError(
                    f"{url}: asked for bytes {offset}- but got Content-Range "
                    f"{resp.headers.get('Content-Range')!r}"
                )
            return offset, None if match.group(3) == "*" else int(match.group(3))
        length = resp.headers.get("Content-Length")
        return 0, int(length) if length is not None else None

    def _finish_unsatisfiable(self, url: str, resp: requests.Response, offset: int, output_file: str) -> None:
        """Answer 416: the part already holds the whole file, or it is stale and is dropped."""
        match = _UNSATISFIED_RANGE.fullmatch(resp.headers.get("Content-Range", ""))
        if match and int(match.group(1)) == offset:
            os.replace(self.part_path, output_file)
            return
        self.part_path.unlink()
        raise IncompleteTransferError(f"{url}: server refused to resume at byte {offset}; restarting")


def resolve_base_url(base_url: str | None = None) -> str:
    """Archive folder URL: the argument, then ``$YCB_GRASP_BASE_URL``, then the official YCB site."""
    return (base_url or os.environ.get(BASE_URL_ENV) or OFFICIAL_BASE_URL).rstrip("/")


def ycb_archive_name(name: str) -> str:
    """File name of an object's official archive, e.g. ``025_mug_google_16k.tgz``."""
    return f"{name}_google_16k.tgz"


def load_hashes(hashes: Mapping[str, str] | str | os.PathLike | None) -> dict[str, str]:
    """Read a hash registry (file name -> ``"sha256:<hex>"`` or bare hex) from a mapping or JSON file."""
    if hashes is None:
        return {}
    if not isinstance(hashes, Mapping):
        path = Path(hashes)
        try:
            hashes = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"cannot read the hash registry {path}: {err}") from err
        if not isinstance(hashes, Mapping):
            raise ValueError(f"hash registry {path} must be a JSON object of file name -> sha256")
    out = {}
    for fname, value in hashes.items():
        if not isinstance(value, str) or not re.fullmatch(r"(sha256:)?[0-9a-fA-F]{64}", value):
            raise ValueError(f"hash registry entry {fname!r}: expected 'sha256:<64 hex digits>', got {value!r}")
        out[str(fname)] = value if value.startswith("sha256:") else f"sha256:{value}"
    return out


def _is_present(root: Path, name: str) -> bool:
    try:
        catalog.find_model_files(root, catalog.spec(name))
    except catalog.ModelsNotFoundError:
        return False
    return True


def _fetch(url: str, fname: str, downloads: Path, known_hash: str | None, progressbar: bool) -> Path:
    """Download ``url`` to ``downloads/fname`` (resuming a part file); hash-checked when known."""
    part = downloads / f"{fname}.part"
    last: Exception | None = None
    for _ in range(MAX_TRANSFERS):
        try:
            return Path(pooch.retrieve(url, known_hash, fname=fname, path=downloads,
                                       downloader=ResumableHTTPDownloader(part, progressbar=progressbar)))
        except requests.exceptions.HTTPError as err:
            raise AssetDownloadError(f"{url}: HTTP {err.response.status_code} {err.response.reason}; "
                                     f"check the base URL and object name") from err
        except requests.exceptions.RequestException as err:
            last = err
        except ValueError as err:  # pooch: hash mismatch (the bad file is already deleted)
            raise CorruptArchiveError(f"{url}: {err}") from err
    raise AssetDownloadError(f"could not download {url} in {MAX_TRANSFERS} attempts: {_one_line(last)}")


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


def _check_member_name(archive: Path, name: str) -> None:
    posix = PurePosixPath(name.replace("\\", "/"))
    if posix.is_absolute() or re.match(r"[A-Za-z]:", name) or ".." in posix.parts:
        raise UnsafeArchiveError(
            f"{archive.name}: member {name!r} would be written outside the target folder "
            f"(absolute path or '..'); refusing to unpack it"
        )


def _extract_tar(archive: Path, into: Path) -> None:
    try:
        with tarfile.open(archive, "r:*") as tar:
            members = tar.getmembers()  # reads the whole stream: truncation surfaces here
            for m in members:
                _check_member_name(archive, m.name)
                if not (m.isfile() or m.isdir()):
                    kind = "link" if (m.issym() or m.islnk()) else "special file"
                    raise UnsafeArchiveError(f"{archive.name}: member {m.name!r} is a {kind}; "
                                             f"archives with links or special files are refused")
            tar.extractall(into, members=members, **({"filter": "data"} if _HAS_DATA_FILTER else {}))
    except tarfile.TarError as err:
        if _HAS_DATA_FILTER and isinstance(err, tarfile.FilterError):
            raise UnsafeArchiveError(f"{archive.name}: {err}") from err
        raise CorruptArchiveError(f"{archive.name} is not a readable tar archive: {_one_line(err)}") from err
    except (EOFError, zlib.error) as err:
        raise CorruptArchiveError(f"{archive.name} is truncated or damaged: {err}") from err


def _extract_zip(archive: Path, into: Path) -> None:
    try:
        with zipfile.ZipFile(archive) as zf:
            infos = zf.infolist()
            for info in infos:
                _check_member_name(archive, info.filename)
                file_type = stat.S_IFMT(info.external_attr >> 16) if info.create_system == 3 else 0
                if file_type not in (0, stat.S_IFREG, stat.S_IFDIR):  # 0: no Unix type recorded
                    kind = "link" if file_type == stat.S_IFLNK else "special file"
                    raise UnsafeArchiveError(f"{archive.name}: member {info.filename!r} is a {kind}; "
                                             f"archives with links or special files are refused")
            zf.extractall(into, members=infos)
    except (zipfile.BadZipFile, EOFError, zlib.error) as err:
        raise CorruptArchiveError(f"{archive.name} is truncated or damaged: {err}") from err


def safe_extract(archive: str | os.PathLike, into: str | os.PathLike) -> None:
    """Unpack a tar (any compression) or zip archive into ``into`` after checking every member.

    Raises:
        UnsafeArchiveError: a member is absolute, has ``..``, or is a link or special file.
        CorruptArchiveError: the archive cannot be read to the end.
    """
    archive, into = Path(archive), Path(into)
    if zipfile.is_zipfile(archive):
        _extract_zip(archive, into)
    else:
        _extract_tar(archive, into)


def _install(archive: Path, dest: Path, pick) -> None:
    """Unpack into a temp folder in ``dest``, then rename what ``pick(tmp)`` returns into place.

    ``pick`` returns ``[(source_path, target_name), ...]`` or raises CorruptArchiveError.
    """
    tmp = Path(tempfile.mkdtemp(prefix=".unpack-", dir=dest))
    try:
        safe_extract(archive, tmp)
        for src, target in pick(tmp):
            os.rename(src, dest / target)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _pick_ycb(name: str, archive: Path, dest: Path):
    def pick(tmp: Path) -> list[tuple[Path, str]]:
        if not (tmp / name / "google_16k" / "textured.obj").is_file():
            raise CorruptArchiveError(f"{archive.name} has no {name}/google_16k/textured.obj")
        if (dest / name).exists():
            raise AssetDownloadError(f"{dest / name} exists but holds no google_16k/textured.obj; "
                                     f"remove it and run the download again")
        return [(tmp / name, name)]
    return pick


def _find_bop_models(tmp: Path) -> Path | None:
    """The ``models/`` folder (not models_eval/models_fine) of an unpacked BOP archive."""
    for candidate in (tmp / "models", *sorted(tmp.glob("*/models"))):
        if (candidate / "models_info.json").is_file() and any(candidate.glob("obj_*.ply")):
            return candidate
    return None


def _pick_bop(archive_label: str, dest: Path):
    def pick(tmp: Path) -> list[tuple[Path, str]]:
        models = _find_bop_models(tmp)
        if models is None:
            raise CorruptArchiveError(f"{archive_label} holds no models/ folder with models_info.json "
                                      f"and obj_*.ply files; is it a BOP models archive?")
        try:
            json.loads((models / "models_info.json").read_text())
        except json.JSONDecodeError as err:
            raise CorruptArchiveError(f"{archive_label}: models/models_info.json is not valid JSON: {err}") from err
        if (dest / "models").exists():
            raise AssetDownloadError(f"{dest / 'models'} already exists but lacks some requested objects; "
                                     f"remove it or choose another --dir")
        return [(models, "models")]
    return pick


def _with_retry(fetch, install, url: str) -> None:
    """Fetch then install; on a corrupt archive delete it and try once more."""
    last: CorruptArchiveError | None = None
    for _ in range(ARCHIVE_ATTEMPTS):
        archive = None
        try:
            archive = fetch()
            install(archive)
            archive.unlink()
            return
        except CorruptArchiveError as err:
            last = err
            if archive is not None:
                archive.unlink(missing_ok=True)
        except UnsafeArchiveError:
            if archive is not None:
                archive.unlink(missing_ok=True)
            raise
    raise CorruptArchiveError(f"{url} gave a corrupt archive {ARCHIVE_ATTEMPTS} times ({last}); "
                              f"the download was deleted, try again later or check the source")


def _install_bop_archive(source: str, dest: Path, downloads: Path,
                         hashes: dict[str, str], progressbar: bool) -> None:
    is_url = re.match(r"https?://", source) is not None
    if is_url:
        fname = PurePosixPath(source.split("?", 1)[0]).name or "ycbv_models.zip"
        _with_retry(lambda: _fetch(source, fname, downloads, hashes.get(fname), progressbar),
                    lambda a: _install(a, dest, _pick_bop(source, dest)), source)
        return
    path = Path(source)
    if not path.is_file():
        raise AssetDownloadError(f"BOP archive {path} does not exist; pass a path or an http(s) URL "
                                 f"(e.g. {BOP_MODELS_URL})")
    known = hashes.get(path.name)
    if known is not None and pooch.file_hash(str(path)) != known.split(":", 1)[1].lower():
        raise CorruptArchiveError(f"{path}: sha256 does not match the registry entry {known}")
    _install(path, dest, _pick_bop(str(path), dest))


def download_assets(objects: list[int | str] | None = None, dest: str | os.PathLike | None = None,
                    base_url: str | None = None, bop_archive: str | os.PathLike | None = None,
                    hashes: Mapping[str, str] | str | os.PathLike | None = None,
                    progressbar: bool = True) -> DownloadReport:
    """Make sure the given objects' models are in ``dest``, downloading what is missing.

    Args:
        objects: obj_ids or names (None = all 21).
        dest: models folder to fill; default ``$YCB_GRASP_MODELS`` if set, else
            :func:`ycb_grasp.sim.objects.default_cache_dir` (where the object library reads).
        base_url: folder URL of the ``<name>_google_16k.tgz`` archives (see module docstring).
        bop_archive: a BOP ``ycbv_models.zip`` path or URL, installed first as ``dest/models``.
        hashes: optional sha256 registry keyed by archive file name (mapping or JSON file).
        progressbar: show tqdm byte counters.

    Raises:
        ValueError: unknown object names or a malformed hash registry.
        AssetDownloadError: network failure, HTTP error, corrupt or unsafe archive.
    """
    names = catalog.resolve_names(objects)
    if dest is None:
        dest = os.environ.get(catalog.ENV_VAR) or catalog.default_cache_dir()
    dest = Path(dest)
    registry = load_hashes(hashes)
    base = resolve_base_url(base_url)
    report = DownloadReport(dest)
    missing = [n for n in names if not (dest.is_dir() and _is_present(dest, n))]
    report.status.update({n: "already-present" for n in names if n not in missing})
    if not missing:
        return report
    dest.mkdir(parents=True, exist_ok=True)
    downloads = dest / DOWNLOADS_SUBDIR
    downloads.mkdir(exist_ok=True)
    try:
        if bop_archive is not None and missing:
            _install_bop_archive(str(bop_archive), dest, downloads, registry, progressbar)
            report.status.update({n: "bop-archive" for n in missing if _is_present(dest, n)})
            missing = [n for n in missing if n not in report.status]
        for name in tqdm(missing, desc="objects", unit="obj", disable=not progressbar or len(missing) < 2):
            url = f"{base}/{ycb_archive_name(name)}"
            fname = ycb_archive_name(name)
            _with_retry(lambda: _fetch(url, fname, downloads, registry.get(fname), progressbar),
                        lambda a, name=name: _install(a, dest, _pick_ycb(name, a, dest)), url)
            report.status[name] = "downloaded"
    finally:
        if not any(downloads.iterdir()):  # part files stay for a resume
            downloads.rmdir()
    return report


def add_subcommand(subparsers: argparse._SubParsersAction) -> None:
    """Register ``ycb-grasp download-assets``."""
    p = subparsers.add_parser(
        "download-assets", help="download the YCB-Video object models into the model cache",
        description="Download the official YCB google_16k archives (and optionally a BOP ycbv_models.zip) "
                    "and unpack them where ycb_grasp looks for models.",
    )
    p.add_argument("--objects", nargs="+", metavar="OBJ",
                   help="objects by names, short names (mug), YCB codes (025) or obj_ids (14) (default: all 21)")
    p.add_argument("--dir", type=Path, default=None,
                   help=f"models folder to fill (default: ${catalog.ENV_VAR} if set, else {catalog.default_cache_dir()})")
    p.add_argument("--base-url", default=None,
                   help=f"folder URL of the <name>_google_16k.tgz archives (default: ${BASE_URL_ENV} or "
                        f"{OFFICIAL_BASE_URL})")
    p.add_argument("--bop-archive", metavar="PATH_OR_URL", default=None,
                   help=f"a BOP ycbv_models.zip to install first, e.g. {BOP_MODELS_URL}")
    p.add_argument("--hashes", metavar="JSON", default=None,
                   help="JSON file of archive file name -> sha256 to verify downloads against")
    p.add_argument("--no-progress", action="store_true", help="hide progress bars")
    p.set_defaults(handler=_run_cli)


def _run_cli(args: argparse.Namespace) -> int:
    keys = list(args.objects) if args.objects else None
    report = download_assets(keys, dest=args.dir, base_url=args.base_url, bop_archive=args.bop_archive,
                             hashes=args.hashes, progressbar=not args.no_progress)
    print(report.summary())
    env_root = os.environ.get(catalog.ENV_VAR)
    if env_root and Path(env_root).resolve() != report.root.resolve():
        print(f"note: ${catalog.ENV_VAR} is set to {env_root}, so ycb_grasp reads models from there, "
              f"not from {report.root}")
    elif args.dir is not None and not env_root and report.root.resolve() != catalog.default_cache_dir().resolve():
        print(f"note: set {catalog.ENV_VAR}={report.root} (or pass root=) so ycb_grasp finds these models")
    return 0
