"""Resumable campaigns: completed shards on disk and a manifest of what is done.

A campaign (``skydock evaluate``, ``mission``, ``sweep``) is split into units of work (an
evaluation batch of one controller, a batch of mission trials, a sweep point). Each
completed unit is written as one shard file (atomically: a killed run never leaves half a
shard) and then recorded in the run folder's manifest ``campaign.json`` (also written
atomically), with the campaign's identity: the resolved config, seed, controllers, episode
or trial count and whatever else defines its results, and the SHA-256 digest of that
identity.

* ``--resume`` continues a killed campaign: units recorded in the manifest are loaded from
  their shards, the others are run; the results are byte for byte those of an uninterrupted
  run, because every unit is defined by (campaign seed, index) alone.
* A run into a folder holding another campaign (any identity key differs), or a partial
  campaign without ``--resume``, or complete results, is refused with one error line naming
  what differs; ``--force`` deletes what the earlier campaign wrote (its shards, logs,
  traces and results) first, so results of two campaigns are never mixed.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from skydock.errors import SkydockError
from skydock.progress import plural
from skydock.runio import _clean, _default, make_run_dir, write_bytes_atomic, write_json_atomic

MANIFEST = "campaign.json"
SHARDS = "shards"
SCHEMA = "skydock-campaign/1"


def canonical_json(obj: Any) -> str:
    """Deterministic JSON text of ``obj`` (sorted keys, no whitespace, numpy values converted)."""
    return json.dumps(_clean(json.loads(json.dumps(obj, default=_default))), sort_keys=True, separators=(",", ":"))


def identity_digest(identity: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of a campaign identity."""
    return hashlib.sha256(canonical_json(identity).encode("utf-8")).hexdigest()


def _differences(old: dict[str, Any], new: dict[str, Any]) -> list[str]:
    keys = sorted(set(old) | set(new))
    out = []
    for k in keys:
        if canonical_json(old.get(k)) != canonical_json(new.get(k)):
            a, b = old.get(k), new.get(k)
            if isinstance(a, (dict, list)) or isinstance(b, (dict, list)) or len(str(a)) + len(str(b)) > 60:
                out.append(k)
            else:
                out.append(f"{k} {a} vs {b}")
    return out


class CampaignState:
    """The manifest and shards of one campaign in run folder ``out``.

    ``kind``: the command (recorded, and part of the identity); ``identity``: what defines
    the results (JSON-serialisable); ``outputs``: the files and folders the campaign writes
    besides its shards (removed by ``force``); ``marker``: the file whose presence marks a
    complete run.
    """

    def __init__(
        self,
        out: str | Path,
        kind: str,
        identity: dict[str, Any],
        *,
        resume: bool = False,
        force: bool = False,
        outputs: Iterable[str] = (),
        marker: str = "metrics.json",
    ) -> None:
        self.out = Path(out)
        self.kind = kind
        self.identity = {"kind": kind, **identity}
        self.digest = identity_digest(self.identity)
        self.outputs = tuple(outputs)
        self.marker = marker
        self.done: dict[str, str] = {}  # unit -> shard file name (relative to shards/)
        self.resumed = 0
        self._open(resume, force)

    # ------------------------------------------------------------------ opening

    def _manifest_path(self) -> Path:
        return self.out / MANIFEST

    def _shard_dir(self) -> Path:
        return self.out / SHARDS

    def _existing(self, names: Iterable[str]) -> list[Path]:
        """The paths in the run folder matching ``names`` (glob patterns allowed)."""
        out: list[Path] = []
        for name in names:
            if any(c in name for c in "*?["):
                out.extend(sorted(self.out.glob(name)))
            elif (self.out / name).exists() or (self.out / name).is_symlink():
                out.append(self.out / name)
        return out

    def _clean(self) -> None:
        """Delete what a campaign writes here (manifest, shards, declared outputs)."""
        for p in self._existing((MANIFEST, SHARDS, *self.outputs)):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p)
            else:
                p.unlink()

    def _open(self, resume: bool, force: bool) -> None:
        out = make_run_dir(self.out)  # one error line for a folder that cannot be created or written
        mpath = self._manifest_path()
        old: dict[str, Any] | None = None
        if mpath.is_file():
            try:
                old = json.loads(mpath.read_text(encoding="utf-8"))
                if not isinstance(old, dict) or not isinstance(old.get("identity"), dict):
                    raise ValueError("not a campaign manifest")
            except (OSError, ValueError) as exc:
                if not force:
                    raise SkydockError(
                        f"output folder {out}: unreadable campaign manifest {MANIFEST} ({exc}); use --force to start over"
                    ) from None
                old = None
        complete = (out / self.marker).exists()
        leftovers = [p.name for p in self._existing((SHARDS, *self.outputs))] if out.is_dir() else []
        if force:
            if out.is_dir():
                self._clean()
        elif old is not None:
            same = old.get("digest") == self.digest
            if not same:
                diff = _differences(old["identity"], self.identity)
                raise SkydockError(
                    f"output folder {out} holds another {old['identity'].get('kind', '?')} campaign "
                    f"(different {', '.join(diff) or 'identity'}); use another --out, or --force to replace it"
                )
            if old.get("complete") and complete and not resume:
                raise SkydockError(
                    f"output folder {out} already holds the results of this campaign ({self.marker}); "
                    "use --force to run it again"
                )
            if not resume:
                raise SkydockError(
                    f"output folder {out} holds a partial run of this campaign "
                    f"({plural(len(old.get('done', {})), 'completed shard')}); continue it with --resume, or start "
                    "over with --force"
                )
            self.done = {str(k): str(v) for k, v in dict(old.get("done", {})).items()}
            self.done = {k: v for k, v in self.done.items() if (self._shard_dir() / v).is_file()}
            self.resumed = len(self.done)
        elif complete or leftovers:
            what = self.marker if complete else ", ".join(leftovers)
            raise SkydockError(
                f"output folder {out} already holds results ({what}) of a run without a campaign manifest; "
                "use another --out, or --force to replace them"
            )
        self._shard_dir().mkdir(exist_ok=True)
        self._write_manifest(complete=False)

    # ------------------------------------------------------------------ units

    def _write_manifest(self, complete: bool) -> None:
        write_json_atomic(
            self._manifest_path(),
            {
                "schema": SCHEMA,
                "kind": self.kind,
                "digest": self.digest,
                "complete": complete,
                "done": dict(sorted(self.done.items())),
                "identity": self.identity,
            },
        )

    def is_done(self, unit: str) -> bool:
        return unit in self.done

    def shard_path(self, unit: str, suffix: str) -> Path:
        """Where unit ``unit``'s shard goes (``suffix`` e.g. ``.npz``)."""
        safe = "".join(c if c.isalnum() or c in "-_." else "_" for c in unit)
        return self._shard_dir() / f"{safe}{suffix}"

    def load_path(self, unit: str) -> Path:
        return self._shard_dir() / self.done[unit]

    def save_npz(self, unit: str, arrays: dict[str, Any]) -> None:
        """Write unit ``unit``'s arrays as one shard (atomically) and record it."""
        import io

        import numpy as np

        buf = io.BytesIO()
        np.savez(buf, **arrays)
        path = self.shard_path(unit, ".npz")
        write_bytes_atomic(path, buf.getvalue())
        self.record(unit, path)

    def load_npz(self, unit: str) -> dict[str, Any]:
        """The arrays of a recorded unit."""
        import numpy as np

        try:
            with np.load(self.load_path(unit), allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise SkydockError(f"shard {self.load_path(unit)} of {self.out}: unreadable ({exc}); use --force") from None

    def save_json(self, unit: str, obj: Any) -> None:
        """Write unit ``unit``'s JSON shard (atomically) and record it."""
        path = self.shard_path(unit, ".json")
        write_json_atomic(path, obj)
        self.record(unit, path)

    def load_json(self, unit: str) -> Any:
        try:
            return json.loads(self.load_path(unit).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise SkydockError(f"shard {self.load_path(unit)} of {self.out}: unreadable ({exc}); use --force") from None

    def record(self, unit: str, path: Path) -> None:
        """Unit ``unit`` is complete: its shard ``path`` (already written atomically) goes in the manifest."""
        self.done[unit] = path.name
        self._write_manifest(complete=False)

    def finish(self) -> None:
        """Every unit is done and the results are written."""
        self._write_manifest(complete=True)


def controller_identity(c: Any) -> dict[str, Any]:
    """What defines a controller's actions, for a campaign's identity: its name, class and parameters.

    A learned policy is identified by the SHA-256 of its weights and normalisation; a PD or
    teacher by its gains (its ``cfg`` / ``gains`` attributes, as text).
    """
    out: dict[str, Any] = {"name": getattr(c, "name", "?"), "class": type(c).__name__}
    import numpy as np

    weights = getattr(c, "weights", None)
    if weights is not None:
        h = hashlib.sha256()
        for W, b in weights:
            h.update(np.ascontiguousarray(W).tobytes())
            h.update(np.ascontiguousarray(b).tobytes())
        for k in ("obs_mean", "obs_std", "log_std"):
            v = getattr(c, k, None)
            h.update(b"-" if v is None else np.ascontiguousarray(v).tobytes())
        h.update(str(getattr(c, "activation", "")).encode())
        out["weights_sha256"] = h.hexdigest()
    for k in ("cfg", "gains", "pd"):
        v = getattr(c, k, None)
        if v is not None:
            out[k] = repr(v)
    return out
