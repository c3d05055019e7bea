"""The episode store: Diffusion-Policy's Zarr layout, plus attributes naming what each key is.

Layout (see docs/dataset-format.md):

    <root>/.zattrs            format, version, env, fps, obs_keys, action_keys, ...
    <root>/data/<key>         time-major arrays, all with the same length on axis 0
    <root>/meta/episode_ends  int64, cumulative end index of each episode
    <root>/meta/<name>        optional per-episode metadata, one row per episode

A Diffusion-Policy replay buffer (no attributes) opens as it is, read-only roles unknown.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from vqbet_cli.artifacts.files import naming
from vqbet_cli.errors import DataError

FORMAT_NAME = "vqbet-episodes"
SCHEMA_VERSION = 1
ROLE_ATTRS = ("obs_keys", "action_keys", "goal_keys", "image_keys")
EPISODE_ENDS = "meta/episode_ends"
# Chunks of about this many bytes (before compression) along the time axis.
TARGET_CHUNK_BYTES = 1 << 20
# Buffered episodes are written once they hold this many bytes.
FLUSH_BYTES = 64 << 20


def _compressor() -> Any:
    import numcodecs

    return numcodecs.Blosc(cname="zstd", clevel=5, shuffle=numcodecs.Blosc.BITSHUFFLE)


def open_zarr_group(path: Path, mode: str = "r") -> Any:
    """Open a Zarr group or explain in one line why `path` is not one."""
    import zarr

    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file or directory")
    if not path.is_dir():
        raise DataError(f"{path}: not a Zarr store (expected a directory)")
    if not ((path / ".zgroup").exists() or (path / "zarr.json").exists()):
        raise DataError(f"{path}: not a Zarr store (no .zgroup or zarr.json)")
    try:
        with naming(path):
            return zarr.open_group(str(path), mode=mode)
    except Exception as exc:  # zarr raises several types for unreadable metadata
        if refused_by_the_system(exc):
            raise
        raise DataError(f"{path}: cannot open as Zarr ({exc})") from exc


def refused_by_the_system(exc: BaseException) -> bool:
    """An OSError that is the system's refusal (permissions, a failing disk: exit 74), not
    a malformed store, which a missing file is, or a corrupt chunk: a codec's OSError (gzip's
    BadGzipFile) carries no errno."""
    missing = isinstance(exc, FileNotFoundError | NotADirectoryError)
    return isinstance(exc, OSError) and exc.errno is not None and not missing


def layout_problems(group: Any) -> list[str]:
    """Every structural problem of an episode store that can be seen without reading data."""
    problems: list[str] = []
    if "data" not in group or not hasattr(group["data"], "array_keys"):
        problems.append("missing group 'data'")
    if EPISODE_ENDS not in group:
        problems.append(f"missing array '{EPISODE_ENDS}'")
        return problems
    ends_arr = group[EPISODE_ENDS]
    if ends_arr.ndim != 1:
        problems.append(f"{EPISODE_ENDS} must be 1-D, has shape {ends_arr.shape}")
        return problems
    if ends_arr.dtype.kind not in "iu":
        problems.append(f"{EPISODE_ENDS} must be an integer array, is {ends_arr.dtype}")
        return problems
    try:
        ends = np.asarray(ends_arr[:], dtype=np.int64)
    except Exception as exc:
        problems.append(f"{EPISODE_ENDS}: cannot decode ({exc})")
        return problems
    if ends_arr.dtype != np.int64:
        problems.append(f"{EPISODE_ENDS} must be int64, is {ends_arr.dtype}")
    if len(ends) and ends[0] <= 0:
        problems.append(f"{EPISODE_ENDS}[0] = {ends[0]}: the first episode is empty")
    bad = np.flatnonzero(np.diff(ends) <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        problems.append(
            f"{EPISODE_ENDS} is not strictly increasing at episode {i} "
            f"({ends[i - 1]} then {ends[i]}; {len(bad)} such places)"
        )
    total = int(ends[-1]) if len(ends) else 0
    if "data" in group:
        for key in sorted(group["data"].array_keys()):
            arr = group["data"][key]
            if arr.ndim == 0 or arr.shape[0] != total:
                problems.append(
                    f"data/{key} has {arr.shape[0] if arr.ndim else 0} steps but "
                    f"{EPISODE_ENDS} ends at {total}"
                )
    if "meta" in group:
        for key in sorted(group["meta"].array_keys()):
            arr = group["meta"][key]
            if key != "episode_ends" and arr.shape[:1] != (len(ends),):
                problems.append(
                    f"meta/{key} has {arr.shape[0] if arr.ndim else 0} rows for "
                    f"{len(ends)} episodes"
                )
    return problems


def iter_row_blocks(
    arr: Any, start: int = 0, stop: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """Read `arr[start:stop]` in chunk-aligned blocks along axis 0, naming a corrupt chunk."""
    stop = arr.shape[0] if stop is None else stop
    rows = arr.chunks[0] if arr.ndim else 1
    pos = start
    while pos < stop:
        end = min(stop, (pos // rows + 1) * rows)
        try:
            with naming(_location(arr)):
                block = arr[pos:end]
        except Exception as exc:
            if refused_by_the_system(exc):
                raise
            raise DataError(
                f"{arr.path}: cannot decode the chunk holding steps {pos}..{end - 1} "
                f"(corrupt or truncated file: {exc})"
            ) from exc
        yield pos, np.asarray(block)
        pos = end


def read_array(arr: Any, sel: slice | None = None) -> np.ndarray:
    """Read a slice of an array in one call; a decoding failure names the bad chunk."""
    sel = slice(None) if sel is None else sel
    start, stop, _ = sel.indices(arr.shape[0])
    try:
        with naming(_location(arr)):
            return np.asarray(arr[start:stop])
    except Exception as exc:
        if refused_by_the_system(exc):
            raise
        # Find the first chunk that does not decode, for a message the user can act on.
        for _ in iter_row_blocks(arr, start, stop):
            pass
        raise


def _location(arr: Any) -> str:
    """Where a Zarr array lies: its folder for a local store, else its path in the store."""
    root = getattr(arr.store, "root", None)
    return str(Path(root) / arr.path) if root is not None else arr.path


def episode_starts(episode_ends: np.ndarray) -> np.ndarray:
    """Global index (E,) of each episode's first step, from the exclusive ends (E,)."""
    return np.concatenate([[0], np.asarray(episode_ends)[:-1]]).astype(np.int64)


class EpisodeStore:
    """An episode store on disk. Open with `EpisodeStore.open`, make with `EpisodeStore.create`."""

    def __init__(self, group: Any, path: Path, writable: bool) -> None:
        self._group = group
        self.path = Path(path)
        self.writable = writable
        self._ends = np.asarray(read_array(group[EPISODE_ENDS]), dtype=np.int64)
        # Episodes appended but not yet written: (data by key, metadata by name).
        self._pending: list[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]] = []
        self._pending_bytes = 0

    # ----- opening and creating -------------------------------------------------
    @classmethod
    def open(cls, path: Path | str, mode: str = "r") -> EpisodeStore:
        """Open an existing store; `mode="a"` to append. Structural problems raise DataError.

        Appending first drops steps past the last episode end: the remains of an append
        that was interrupted before its episode was recorded.
        """
        if mode not in ("r", "a"):
            raise ValueError(f"mode must be 'r' or 'a', not {mode!r}")
        group = open_zarr_group(Path(path), mode="r+" if mode == "a" else "r")
        if mode == "a":
            with naming(path):
                _drop_unfinished_episode(group)
        problems = layout_problems(group)
        if problems:
            more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
            raise DataError(
                f"{path}: not a valid episode store: {problems[0]}{more}; "
                "run `vqbet data validate` for the full list"
            )
        return cls(group, Path(path), writable=(mode == "a"))

    @classmethod
    def create(
        cls,
        path: Path | str,
        *,
        env: str | None,
        fps: float | None,
        obs_keys: Sequence[str] = (),
        action_keys: Sequence[str] = (),
        goal_keys: Sequence[str] = (),
        image_keys: Sequence[str] = (),
        attrs: Mapping[str, Any] | None = None,
    ) -> EpisodeStore:
        """Create an empty store at `path`, which must not exist yet (or be an empty folder)."""
        import zarr

        path = Path(path)
        if path.exists() and (not path.is_dir() or any(path.iterdir())):
            raise DataError(f"{path} already exists")
        with naming(path):
            group = zarr.open_group(str(path), mode="w-", zarr_format=2)
            group.create_group("data")
            group.create_group("meta")
            group.create_array(
                EPISODE_ENDS, shape=(0,), chunks=(4096,), dtype="i8", compressors=_compressor()
            )
            group.attrs.update(
                {
                    "format": FORMAT_NAME,
                    "version": SCHEMA_VERSION,
                    "env": env,
                    "fps": fps,
                    "obs_keys": list(obs_keys),
                    "action_keys": list(action_keys),
                    "goal_keys": list(goal_keys),
                    "image_keys": list(image_keys),
                    **dict(attrs or {}),
                }
            )
        return cls(group, path, writable=True)

    # ----- what is in it --------------------------------------------------------
    @property
    def attrs(self) -> dict[str, Any]:
        return dict(self._group.attrs)

    @property
    def is_native(self) -> bool:
        """True for a store written by this tool; False for a foreign replay buffer."""
        return self.attrs.get("format") == FORMAT_NAME

    @property
    def env(self) -> str | None:
        return self.attrs.get("env")

    @property
    def fps(self) -> float | None:
        return self.attrs.get("fps")

    def role(self, name: str) -> list[str]:
        """Keys of one role: 'obs', 'action', 'goal' or 'image'."""
        return list(self.attrs.get(f"{name}_keys", []))

    @property
    def episode_ends(self) -> np.ndarray:
        return self._ends.copy()

    @property
    def episode_starts(self) -> np.ndarray:
        return episode_starts(self._ends)

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(np.concatenate([[0], self._ends])).astype(np.int64)

    @property
    def n_episodes(self) -> int:
        return len(self._ends)

    @property
    def n_steps(self) -> int:
        return int(self._ends[-1]) if len(self._ends) else 0

    @property
    def keys(self) -> list[str]:
        return sorted(self._schema())

    @property
    def meta_keys(self) -> list[str]:
        if self._pending:
            return sorted(self._pending[0][1])
        return sorted(k for k in self._group["meta"].array_keys() if k != "episode_ends")

    def array(self, key: str) -> Any:
        """The Zarr array behind `data/<key>`."""
        self.flush()
        if key not in self.keys:
            raise DataError(f"{self.path}: no key '{key}' (keys: {', '.join(self.keys)})")
        return self._group["data"][key]

    def meta(self, name: str) -> np.ndarray:
        """Per-episode metadata `meta/<name>`, one row per episode."""
        self.flush()
        if name not in self.meta_keys:
            raise DataError(f"{self.path}: no episode metadata '{name}'")
        return read_array(self._group["meta"][name])

    def read(self, key: str, sel: slice | None = None) -> np.ndarray:
        """All steps of one key (or a slice of them) as a numpy array."""
        return read_array(self.array(key), sel)

    def episode_slice(self, index: int) -> slice:
        if not -self.n_episodes <= index < self.n_episodes:
            raise DataError(f"{self.path}: no episode {index} (it has {self.n_episodes})")
        index %= self.n_episodes
        start = 0 if index == 0 else int(self._ends[index - 1])
        return slice(start, int(self._ends[index]))

    def episode(self, index: int, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
        """One episode's arrays, by key."""
        sel = self.episode_slice(index)
        return {key: self.read(key, sel) for key in (keys or self.keys)}

    # ----- writing --------------------------------------------------------------
    def append_episode(
        self, data: Mapping[str, np.ndarray], meta: Mapping[str, Any] | None = None
    ) -> None:
        """Append one episode: every key, all the same length; optional per-episode metadata.

        Episodes are buffered and written in large slabs (whole chunks compress once); call
        `flush()` or `close()`, or use the store as a context manager, to write the rest.
        Data is written before the episode ends, so an interruption leaves the earlier
        episodes intact (partial rows are dropped on the next append-open).
        """
        if not self.writable:
            raise DataError(f"{self.path} is open read-only")
        arrays = {key: np.asarray(value) for key, value in data.items()}
        arrays = self._check_episode(arrays)
        metadata = {name: np.asarray(value) for name, value in (meta or {}).items()}
        self._check_meta(metadata)
        length = next(iter(arrays.values())).shape[0]
        self._pending.append((arrays, metadata))
        self._pending_bytes += sum(v.nbytes for v in arrays.values())
        self._ends = np.append(self._ends, self.n_steps + length).astype(np.int64)
        if self._pending_bytes >= FLUSH_BYTES:
            self.flush()

    def flush(self) -> None:
        """Write buffered episodes: data first, then metadata, then their episode ends."""
        if not self._pending:
            return
        with naming(self.path):
            self._write_pending()
        self._pending.clear()
        self._pending_bytes = 0

    def _write_pending(self) -> None:
        committed = len(self._ends) - len(self._pending)
        start = int(self._ends[committed - 1]) if committed else 0
        for key in self._pending[0][0]:
            value = np.concatenate([episode[key] for episode, _ in self._pending])
            arr = self._data_array_for(key, value)
            arr.resize((start + len(value), *arr.shape[1:]))
            arr[start:] = value
        for name in self._pending[0][1]:
            value = np.stack([metadata[name] for _, metadata in self._pending])
            arr = self._meta_array_for(name, value)
            arr.resize((committed + len(value), *arr.shape[1:]))
            arr[committed:] = value
        ends = _complete_chunks(self._group[EPISODE_ENDS])
        ends.resize((len(self._ends),))
        ends[committed:] = self._ends[committed:]

    def close(self) -> None:
        self.flush()

    def __enter__(self) -> EpisodeStore:
        return self

    def __exit__(self, *exc: object) -> None:
        # Flush on errors and Ctrl-C too: the finished episodes are worth keeping.
        self.close()

    def _schema(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        if self._pending:
            return {k: (v.shape[1:], v.dtype) for k, v in self._pending[0][0].items()}
        data = self._group["data"]
        return {k: (tuple(data[k].shape[1:]), data[k].dtype) for k in data.array_keys()}

    def _check_episode(self, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        if not arrays:
            raise DataError("an episode needs at least one key")
        lengths = {key: value.shape[0] if value.ndim else 0 for key, value in arrays.items()}
        if len(set(lengths.values())) != 1:
            raise DataError(f"episode keys differ in length: {lengths}")
        if next(iter(lengths.values())) == 0:
            raise DataError("an episode needs at least one step")
        schema = self._schema()
        if schema and set(schema) != set(arrays):
            raise DataError(
                f"episode keys {sorted(arrays)} differ from the store's {sorted(schema)}"
            )
        for key, (shape, dtype) in schema.items():
            value = arrays[key]
            if value.shape[1:] != shape:
                raise DataError(
                    f"data/{key}: step shape {value.shape[1:]} differs from the store's {shape}"
                )
            if value.dtype != dtype:
                if not np.can_cast(value.dtype, dtype, casting="same_kind"):
                    raise DataError(
                        f"data/{key}: dtype {value.dtype} differs from the store's {dtype}"
                    )
                arrays[key] = value.astype(dtype)
        return arrays

    def _check_meta(self, metadata: Mapping[str, np.ndarray]) -> None:
        if "episode_ends" in metadata:
            raise DataError("'episode_ends' is reserved")
        known = set(self._pending[0][1]) if self._pending else set(self.meta_keys)
        if self.n_episodes and set(metadata) != known:
            raise DataError(
                f"episode metadata {sorted(metadata)} differs from the earlier "
                f"episodes' {sorted(known)}"
            )

    def _data_array_for(self, key: str, value: np.ndarray) -> Any:
        if key in self._group["data"].array_keys():
            return _complete_chunks(self._group["data"][key])
        rows = int(max(1, min(TARGET_CHUNK_BYTES // _row_bytes(value), 1 << 16)))
        return _complete_chunks(
            self._group.create_array(
                f"data/{key}",
                shape=(0, *value.shape[1:]),
                chunks=(rows, *value.shape[1:]),
                dtype=value.dtype,
                compressors=_compressor(),
            )
        )

    def _meta_array_for(self, name: str, value: np.ndarray) -> Any:
        meta = self._group["meta"]
        if name in meta.array_keys():
            return _complete_chunks(meta[name])
        return _complete_chunks(
            meta.create_array(
                name,
                shape=(0, *value.shape[1:]),
                chunks=(4096, *value.shape[1:]),
                dtype=value.dtype,
                compressors=_compressor(),
            )
        )

    # ----- content identity -----------------------------------------------------
    def fingerprint(self) -> str:
        """sha256 of the decoded content (names, dtypes, shapes, values), not of the bytes.

        Two stores holding the same arrays share it however they were chunked or compressed.
        """
        digest = hashlib.sha256()
        for section in ("data", "meta"):
            for key in sorted(self._group[section].array_keys()):
                arr = self._group[section][key]
                digest.update(f"{section}/{key}|{arr.dtype.str}|{arr.shape}\n".encode())
                for _, block in iter_row_blocks(arr):
                    digest.update(np.ascontiguousarray(block).tobytes())
        return digest.hexdigest()


def iter_episodes(
    store: EpisodeStore, keys: Sequence[str] | None = None, block_bytes: int = 64 << 20
) -> Iterator[dict[str, np.ndarray]]:
    """Every episode in order, reading each key in large blocks so chunks decode once."""
    keys = list(keys or store.keys)
    arrays = {key: store.array(key) for key in keys}
    row_bytes = max(_row_bytes(arr) for arr in arrays.values())
    block_rows = max(1, block_bytes // row_bytes)
    buffers: dict[str, np.ndarray] = {}
    buffer_start = buffer_end = 0
    for start, end in zip(store.episode_starts.tolist(), store.episode_ends.tolist(), strict=True):
        if end > buffer_end:
            # Keep the unread tail and read on past this episode's end.
            stop = min(store.n_steps, max(end, buffer_end + block_rows))
            for key in keys:
                tail = buffers[key][start - buffer_start :] if key in buffers else None
                fresh = read_array(arrays[key], slice(max(buffer_end, start), stop))
                buffers[key] = (
                    fresh if tail is None or not len(tail) else np.concatenate([tail, fresh])
                )
            buffer_start, buffer_end = start, stop
        yield {key: buffers[key][start - buffer_start : end - buffer_start] for key in keys}


def _row_bytes(arr: Any) -> int:
    return max(1, int(np.prod(arr.shape[1:], dtype=np.int64)) * arr.dtype.itemsize)


def _complete_chunks(arr: Any) -> Any:
    # Zarr 3 skips chunks equal to the fill value; writing them all lets validation tell a
    # deleted chunk file from an all-zero one (Diffusion Policy's Zarr 2 wrote them all too).
    return arr.with_config({"write_empty_chunks": True})


def _drop_unfinished_episode(group: Any) -> None:
    if EPISODE_ENDS not in group or "data" not in group:
        return
    ends = np.asarray(group[EPISODE_ENDS][:], dtype=np.int64)
    total = int(ends[-1]) if len(ends) else 0
    for key in group["data"].array_keys():
        arr = group["data"][key]
        if arr.ndim and arr.shape[0] > total:
            arr.resize((total, *arr.shape[1:]))
    for key in group["meta"].array_keys() if "meta" in group else []:
        arr = group["meta"][key]
        if key != "episode_ends" and arr.ndim and arr.shape[0] > len(ends):
            arr.resize((len(ends), *arr.shape[1:]))


def missing_chunk_files(arr: Any, root: Path) -> list[str]:
    """Chunk files a local Zarr v2 array should have but lacks (Zarr would read them as fill)."""
    if getattr(arr.metadata, "zarr_format", 2) != 2 or arr.shape[0] == 0:
        return []
    folder = Path(root) / arr.path
    if not folder.is_dir():
        return []
    separator = getattr(arr.metadata, "dimension_separator", ".") or "."
    grid = [int(np.ceil(s / c)) for s, c in zip(arr.shape, arr.chunks, strict=True)]
    present = set(os.listdir(folder)) if separator == "." else None
    missing = []
    for index in np.ndindex(*grid):
        name = separator.join(str(i) for i in index)
        exists = name in present if present is not None else (folder / name).exists()
        if not exists:
            missing.append(name)
    return missing


def keep_first_episodes(path: Path, count: int) -> None:
    """Cut a writable store back to its first `count` episodes.

    For taking over a store whose writer was killed: whatever it wrote past the episodes
    it had confirmed (an episode end, rows, metadata) is dropped, so they can be written
    again without being doubled."""
    group = open_zarr_group(Path(path), mode="r+")
    ends = group[EPISODE_ENDS]
    if ends.shape[0] < count:
        raise DataError(f"{path}: holds {ends.shape[0]} episodes, fewer than {count}")
    ends.resize((count,))
    _drop_unfinished_episode(group)
