"""deploy/ for a cluster (issue 14 item 7): the Kubernetes manifests pass the Kubernetes
API schemas (kubernetes-validate, strict: no unknown field), every container's arguments
are ones crowdtrack's own command line accepts, the workers' StatefulSet shares every tile
exactly once, every Secret and ConfigMap mounted is defined, and every client's zenoh
configuration connects to the router Service explicitly with multicast off."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

DEPLOY = Path(__file__).resolve().parent.parent / "deploy"
K8S = DEPLOY / "k8s"


def _docs() -> list[dict]:
    return [d for f in sorted(K8S.glob("*.yaml")) for d in yaml.safe_load_all(f.read_text())
            if d]


def _containers() -> list[tuple[dict, dict]]:
    out = []
    for d in _docs():
        if d["kind"] in ("Deployment", "StatefulSet"):
            out += [(d, c) for c in d["spec"]["template"]["spec"]["containers"]]
    return out


def _stream() -> dict:
    return next(d for d in _docs() if d["kind"] == "ConfigMap"
                and d["metadata"]["name"] == "crowdtrack-stream")["data"]


def test_manifests_pass_the_kubernetes_schemas_strictly():
    files = [str(f) for f in sorted(K8S.glob("*.yaml"))]
    assert len(files) >= 7
    p = subprocess.run([sys.executable, "-m", "kubernetes_validate", "--strict", *files],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr


def test_an_unknown_field_is_refused(tmp_path):
    bad = (K8S / "router.yaml").read_text().replace("replicas: 1", "replicas: 1\n  replica: 2")
    (tmp_path / "bad.yaml").write_text(bad)
    p = subprocess.run([sys.executable, "-m", "kubernetes_validate", "--strict",
                        str(tmp_path / "bad.yaml")], capture_output=True, text=True)
    assert p.returncode != 0 and "replica" in p.stdout + p.stderr


def test_kustomization_applies_every_manifest_but_the_example_secrets():
    k = yaml.safe_load((DEPLOY / "kustomization.yaml").read_text())
    listed = {Path(r).name for r in k["resources"]}
    assert listed == {f.name for f in K8S.glob("*.yaml")} - {"secrets.example.yaml"}
    for gen in k["configMapGenerator"]:
        for f in gen["files"]:
            assert (DEPLOY / f).is_file(), f


def test_every_container_runs_a_crowdtrack_command_line_that_parses():
    from crowdtrack.cli import build_parser

    env = dict(_stream(), POD_NAME="crowdtrack-tracker-0")
    seen = set()
    for _, c in _containers():
        args = [re.sub(r"\$\((\w+)\)", lambda m: env[m.group(1)], a) for a in c["args"]]
        ns = build_parser().parse_args(args)  # exits (SystemExit) on an unknown flag
        seen.add(args[0])
        assert ns.zenoh_config.startswith("/etc/crowdtrack/"), args
        if args[0] != "router":
            assert ns.stream == env["STREAM"] and ns.tiles == env["TILES"]
    assert seen == {"router", "ingest", "merger", "tracker"}


def test_the_statefulset_shares_every_tile_exactly_once():
    from crowdtrack.tiling import parse_tiles
    from crowdtrack.tracker.command import share_tiles

    s = _stream()
    sts = next(d for d in _docs() if d["kind"] == "StatefulSet")
    assert sts["spec"]["replicas"] == int(s["WORKERS"])
    (c,) = sts["spec"]["template"]["spec"]["containers"]
    assert "$(POD_NAME)/$(WORKERS)" in c["args"]
    name = sts["metadata"]["name"]
    tiles = sorted(t for k in range(int(s["WORKERS"]))
                   for t in share_tiles(f"{name}-{k}/{s['WORKERS']}", s["TILES"]))
    rows, cols = parse_tiles(s["TILES"])
    assert tiles == list(range(rows * cols))


def test_every_mounted_secret_and_configmap_is_defined_and_clients_connect_explicitly():
    import zenoh

    docs = _docs()
    secrets = {d["metadata"]["name"]: d for d in docs if d["kind"] == "Secret"}
    maps = {d["metadata"]["name"] for d in docs if d["kind"] == "ConfigMap"}
    maps |= {g["name"] for g in yaml.safe_load(
        (DEPLOY / "kustomization.yaml").read_text())["configMapGenerator"]}
    for d, c in _containers():
        vols = {v["name"]: v for v in d["spec"]["template"]["spec"]["volumes"]}
        for m in c["volumeMounts"]:
            v = vols[m["name"]]
            if "secret" in v:
                assert v["secret"]["secretName"] in secrets, v
            elif "configMap" in v:
                assert v["configMap"]["name"] in maps, v
        config = next(a for a in c["args"] if a.endswith(".json5"))
        if "/client/" in config:  # a service's own credentials, from crowdtrack-clients
            key = Path(config).name
            text = secrets["crowdtrack-clients"]["stringData"][key]
            conf = zenoh.Config.from_json5(text)
            assert conf.get_json("connect/endpoints") == '["tls/crowdtrack-router:7447"]'
            assert conf.get_json("scouting/multicast/enabled") == "false"
            user = Path(config).stem
            assert f'user: "{user}"' in text
    router = (DEPLOY / "zenoh-router.json5").read_text()
    assert "multicast: { enabled: false }" in router


@pytest.mark.parametrize("line", ["COPY pyproject.toml setup.py README.md ./",
                                  "COPY shared shared", "COPY services services"])
def test_the_container_image_copies_what_exists(line):
    text = (DEPLOY / "container" / "Dockerfile").read_text()
    assert line in text
    for name in line.split()[1:-1]:
        assert (DEPLOY.parent / name).exists(), name


@pytest.mark.parametrize(("args", "says"), [
    (["--tiles", "4x4", "--share", "9/8"], "--share 9/8: give K/N"),
    (["--tiles", "4x4", "--share", "crowdtrack-tracker/8"], "pod name ending in -K"),
    (["--tiles", "2x4", "--share", "0/9"], "9 workers for 8 tiles"),
    (["--tiles", "2x2", "--share", "0/2", "--tile", "1"], "--share and --tile"),
])
def test_a_bad_share_is_refused_before_anything_starts(args, says):
    p = subprocess.run([sys.executable, "-m", "crowdtrack", "tracker", "--stream", "s", *args],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and says in p.stderr and "Traceback" not in p.stderr, p.stderr
