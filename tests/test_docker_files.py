"""The Dockerfile, docker-compose.yml and the scripts name only things that exist, and the image runs
the entry points the tests run natively (no Docker engine needed: files are parsed and checked).

Every ``rhyme ...`` command line in them is checked against the real Typer app: the sub-command
exists and takes every option given; every file copied or run exists in the repository.
"""

from __future__ import annotations

import re
import shlex
import subprocess
import tomllib
from pathlib import Path
from typing import Any

import pytest
import typer
import yaml

REPO = Path(__file__).resolve().parents[1]
DOCKER = REPO / "docker"
WORKDIR = "/app"  # the image's WORKDIR (checked below): /app/X is the repository's X


def _compose() -> dict[str, Any]:
    return yaml.safe_load((DOCKER / "docker-compose.yml").read_text())


def _defaults(value: str) -> str:
    """Compose interpolation with every variable unset: ``${NAME:-default}`` -> ``default``."""
    return re.sub(r"\$\{[A-Z0-9_]+:-([^}]*)\}", r"\1", value)


def _dockerfile() -> list[tuple[str, str]]:
    """(instruction, arguments) with continuation lines joined and comments dropped."""
    lines, current = [], ""
    for raw in (DOCKER / "Dockerfile").read_text().splitlines():
        if not current and (not raw.strip() or raw.lstrip().startswith("#")):
            continue
        current += raw.rstrip("\\").strip() + " "
        if not raw.rstrip().endswith("\\"):
            word, _, rest = current.strip().partition(" ")
            lines.append((word.upper(), rest.strip()))
            current = ""
    return lines


def _scripts() -> dict[str, str]:
    return tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]


def _cli_command(entry: str) -> Any:
    module, _, attr = entry.partition(":")
    app = getattr(__import__(module, fromlist=[attr]), attr)
    return typer.main.get_command(app)


def _repo_path(path: str) -> Path:
    assert path.startswith(WORKDIR + "/"), f"{path} is not under the image's WORKDIR {WORKDIR}"
    return REPO / path[len(WORKDIR) + 1 :]


def check_invocation(argv: list[str]) -> None:
    """``argv`` runs a console script of this package with a sub-command and options it has."""
    exe = Path(argv[0]).name
    assert Path(argv[0]).parent.name == "bin" and Path(argv[0]).parent.parent.name == ".venv", argv[0]
    scripts = _scripts()
    assert exe in scripts, f"{exe} is not a [project.scripts] entry point ({sorted(scripts)})"
    command = _cli_command(scripts[exe])
    args = argv[1:]
    while hasattr(command, "commands"):  # a group (typer vendors its own click classes)
        assert args and args[0] in command.commands, f"{exe}: no sub-command {args[:1]}"
        command, args = command.commands[args[0]], args[1:]
    known = {opt for p in command.params for opt in p.opts}
    for arg in args:
        if arg.startswith("--"):
            assert arg.split("=")[0] in known, f"{' '.join(argv[:3])}: no option {arg} ({sorted(known)})"
    # The options parse: click converts and validates them as the real run would.
    ctx = command.make_context(exe, list(args), resilient_parsing=False)
    ctx.close()


def _shell_rhyme_lines(path: Path) -> list[list[str]]:
    """The ``.venv/bin/rhyme ...`` command lines of a shell script (variables left as words)."""
    out = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("#") or ".venv/bin/rhyme " not in line:
            continue
        words = shlex.split(line[line.index(".venv/bin/rhyme") :])
        out.append(words)
    return out


def _expand(words: list[str], env: dict[str, str]) -> list[str]:
    def sub(word: str) -> str:
        return re.sub(r"\$\{?([A-Z_]+)\}?", lambda m: env.get(m.group(1), m.group(0)), word)

    return [sub(w) for w in words]


# -- the image -----------------------------------------------------------------------------


def test_dockerfile_is_slim_python_non_root_with_egl_and_copies_only_what_exists() -> None:
    steps = _dockerfile()
    assert steps[0] == ("FROM", "python:3.11-slim")
    assert ("WORKDIR", WORKDIR) in steps
    copies = [args.split() for word, args in steps if word == "COPY"]
    for *sources, _dest in copies:
        for src in sources:
            assert (REPO / src).exists(), f"COPY {src}: not in the repository"
    runs = " ".join(args for word, args in steps if word == "RUN")
    assert "bash scripts/setup.sh" in runs  # the repository's own install path (torch pinned there)
    assert "torch==2.13.0" in (REPO / "scripts" / "setup.sh").read_text()
    assert "download.pytorch.org/whl/cpu" in " ".join(args for word, args in steps if word == "ARG")
    users = [args for word, args in steps if word == "USER"]
    assert users and users[-1] not in ("root", "0")
    env = " ".join(args for word, args in steps if word == "ENV")
    assert "MUJOCO_GL=egl" in env
    setup = (REPO / "scripts" / "setup.sh").read_text()
    assert "libegl1" in setup and "libegl-mesa0" in setup and "libgl1" in setup
    # Every package the code needs is copied in.
    packages = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    copied = {src.rstrip("/") for *sources, _ in copies for src in sources}
    for pattern in packages["include"]:
        assert pattern.rstrip("*") in copied, f"package {pattern} is not copied into the image"
    cmd = next(args for word, args in steps if word == "CMD")
    check_invocation(yaml.safe_load(cmd))


def test_build_context_leaves_out_local_state() -> None:
    ignored = (DOCKER / "Dockerfile.dockerignore").read_text().split()
    assert {".venv", "data", "runs", "artifacts", ".git"} <= set(ignored)


# -- the compose stack -------------------------------------------------------------------


def test_compose_services_build_this_image_and_mount_the_volumes() -> None:
    doc = _compose()
    services = doc["services"]
    assert set(services) == {"api", "bootstrap"}
    for name, svc in services.items():
        build = svc["build"]
        context = (DOCKER / build["context"]).resolve()
        assert context == REPO, f"{name}: build context {context}"
        assert (context / build["dockerfile"]).resolve() == DOCKER / "Dockerfile"
    assert set(doc["volumes"]) == {"models", "store"}
    api_mounts = {m.split(":")[0]: m.split(":")[1] for m in services["api"]["volumes"]}
    assert api_mounts == {"models": "/models", "store": "/store"}
    boot_mounts = {m.split(":")[0]: m.split(":")[1] for m in services["bootstrap"]["volumes"]}
    assert boot_mounts == api_mounts
    assert services["api"]["depends_on"]["bootstrap"]["condition"] == "service_completed_successfully"
    assert services["bootstrap"]["restart"] == "no"


def test_api_serves_the_bootstrapped_manifest_and_is_health_checked() -> None:
    services = _compose()["services"]
    argv = [_defaults(str(w)) for w in services["api"]["command"]]
    assert _repo_path(argv[0]).parent.parent.name == ".venv"
    check_invocation(argv)
    opts = dict(zip(argv[2::2], argv[3::2], strict=False))
    boot_env = services["bootstrap"]["environment"]
    assert opts["--manifest"] == _defaults(boot_env["MODELS"]) + "/manifest.json"
    assert opts["--store"] == f"{_defaults(boot_env['STORE'])}/{_defaults(boot_env['DEMONSTRATOR'])}"
    from server.settings import MODES
    from sim.demonstrators import SPHERE_DEMONSTRATORS

    assert opts["--mode"] in MODES and opts["--demonstrator"] in SPHERE_DEMONSTRATORS
    port = opts["--port"]
    assert any(str(p).endswith(f":{port}") for p in services["api"]["ports"])
    check = services["api"]["healthcheck"]["test"]
    assert check[0] == "CMD" and f"127.0.0.1:{port}/healthz" in check[-1]
    assert (
        _repo_path(check[1]).name == "python" and "-m venv .venv" in (REPO / "scripts/setup.sh").read_text()
    )
    compile(check[-1], "healthcheck", "exec")  # the probe is valid Python


def test_bootstrap_runs_exactly_rhyme_reproduce_demo_into_the_models_volume() -> None:
    services = _compose()["services"]
    cmd = services["bootstrap"]["command"]
    assert cmd[0] == "bash"
    script = _repo_path(cmd[1])
    assert script.is_file()
    subprocess.run(["bash", "-n", str(script)], check=True)  # shell syntax
    env = {k: _defaults(str(v)) for k, v in services["bootstrap"]["environment"].items()}
    lines = _shell_rhyme_lines(script)
    assert [w[:4] for w in lines] == [[".venv/bin/rhyme", "reproduce", "--preset", "demo"]]
    argv = _expand(lines[0], env)
    assert argv == [".venv/bin/rhyme", "reproduce", "--preset", "demo", "--out", "/models/demo"]
    check_invocation(argv)


@pytest.mark.parametrize("script", ["scripts/serve.sh", "scripts/test.sh", "scripts/setup.sh"])
def test_scripts_parse_and_their_rhyme_commands_exist(script: str) -> None:
    path = REPO / script
    subprocess.run(["bash", "-n", str(path)], check=True)
    env = {
        "MANIFEST": "artifacts/tiny/manifest.json",
        "DEMONSTRATOR": "sphere-easy",
        "MODELS": "artifacts/tiny",
    }
    env |= {"HOST": "127.0.0.1", "PORT": "8000", "STORE": "artifacts/store", "MODE": "rhyme-ot"}
    for words in _shell_rhyme_lines(path):
        argv = [w for w in _expand(words, env) if w != '"$@"' and not w.startswith("${")]
        check_invocation(argv)


def test_serve_sh_bootstraps_the_same_demo_models_as_compose() -> None:
    lines = {tuple(w[:2]): w for w in _shell_rhyme_lines(REPO / "scripts" / "serve.sh")}
    reproduce = lines[(".venv/bin/rhyme", "reproduce")]
    assert reproduce[2:4] == ["--preset", "demo"] and reproduce[4] == "--out"
    serve = lines[(".venv/bin/rhyme", "serve")]
    assert "--manifest" in serve and "--demonstrator" in serve
