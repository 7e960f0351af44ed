"""Cache keys: what an action's output depends on, hashed.

    key = sha256(canonical_json({
        "inputs": {port: content digest of the input bytes (or a Merkle root of a clip set)},
        "static": sha256(canonical_json({stage, version, code, params, env, schema, granularity, expand})),
        "unit":   the clip / group id,
    }))

Inputs enter by content, never by upstream key: a rebuilt upstream that yields the same bytes
leaves every downstream key unchanged (early cutoff).
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
from dataclasses import dataclass
from typing import Any

from .codedigest import CodeDigest, code_digest
from .digest import digest_json
from .params import params_to_json
from .stage import Stage


@dataclass(frozen=True)
class StaticKey:
    """The per-stage part of every key of that stage, with its ingredients kept for reasons."""

    digest: str
    version: str
    code: CodeDigest
    params: dict[str, Any]
    params_digest: str
    env: dict[str, Any]
    env_digest: str
    schema: str
    schema_version: str


def static_key(stage: Stage, params: Any, env: dict[str, Any], env_digest: str) -> StaticKey:
    code = stage_code_digest(stage)
    params_json = params_to_json(params)
    params_digest = digest_json(params_json)
    ingredients = {
        "stage": stage.name, "version": stage.version, "code": code.digest, "params": params_digest,
        "env": env_digest, "schema": [stage.output.name, stage.output.version],
        "granularity": stage.granularity, "expand": stage.expand,
    }
    if stage.family is not None:  # a family instance: its family and bindings (pipeline.family)
        from .family import canonical_bindings

        ingredients["family"] = [stage.family.name, canonical_bindings(stage.bound)]
    return StaticKey(digest=digest_json(ingredients), version=stage.version, code=code, params=params_json,
                     params_digest=params_digest, env=env, env_digest=env_digest, schema=stage.output.name,
                     schema_version=stage.output.version)


def stage_code_digest(stage: Stage) -> CodeDigest:
    """The code digest of a stage: its function's module (a family instance: those of its function
    and bindings, pipeline.family), each with its transitive in-repo imports."""
    if stage.family is not None:
        from .family import code_modules

        modules = code_modules(stage.func, stage.bound)
    else:
        modules = (stage.module,)
    files: dict[str, str] = {}
    for name in modules:
        files.update(code_digest(name, sys.modules[name].__file__).files)
    files = dict(sorted(files.items()))
    return CodeDigest(digest=digest_json(files), files=files)


_SAFE = re.compile(r"[A-Za-z0-9 _./:+=@#,;~!$%&()*\[\]{}<>?^|-]*")


def quote(text: str) -> str:
    """``text`` as a canonical JSON string (fast for the common plain-ASCII ids)."""
    if _SAFE.fullmatch(text):
        return f'"{text}"'
    return json.dumps(text, ensure_ascii=False)


def unit_key(static_digest: str, unit: str, port_digests: dict[str, str | None]) -> str:
    """The action key of one unit; equal to ``digest_json`` of the documented dict, built fast."""
    parts = [f"{quote(p)}:{json.dumps(port_digests[p])}" for p in sorted(port_digests)]
    return key_from_parts(static_digest, quote(unit), parts)


def key_from_parts(static_digest: str, quoted_unit: str, port_parts: list[str]) -> str:
    """The key text from its pieces: ``port_parts`` are ``"<port>":"<digest>"`` in sorted port
    order, ``quoted_unit`` is ``quote(unit)``. The planner's no-op path calls this directly."""
    text = f'{{"inputs":{{{",".join(port_parts)}}},"static":"{static_digest}","unit":{quoted_unit}}}'
    return hashlib.sha256(text.encode("utf-8")).hexdigest()
