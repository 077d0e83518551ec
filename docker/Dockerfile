# RHyME service image: CPU torch, MuJoCo rendering through Mesa EGL, a non-root user.
#
#   docker compose -f docker/docker-compose.yml up        (from the repository root)
#
# Installed by the repository's own path (scripts/setup.sh): Mesa EGL from Debian, torch
# pinned to 2.13.0, then `pip install -e ".[dev]"` into /app/.venv, so the image runs the
# same `.venv/bin/rhyme` entry point the tests and scripts/serve.sh run natively.
FROM python:3.11-slim

# The CPU wheel index: with it pip takes torch==2.13.0+cpu instead of the multi-GB CUDA build.
ARG PIP_EXTRA_INDEX_URL=https://download.pytorch.org/whl/cpu
ENV PIP_EXTRA_INDEX_URL=${PIP_EXTRA_INDEX_URL} \
    PIP_NO_CACHE_DIR=1 \
    PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    MUJOCO_GL=egl \
    PYOPENGL_PLATFORM=egl

WORKDIR /app
# Dependencies first (a layer that survives code edits), then the code.
COPY pyproject.toml setup.py README.md rhyme_cli.py rhyme_gym.py ./
COPY scripts/ scripts/
COPY sim/ sim/
COPY rhyme_data/ rhyme_data/
COPY rhyme_common/ rhyme_common/
COPY training/ training/
COPY retrieval/ retrieval/
COPY server/ server/
COPY client/ client/
COPY docker/bootstrap.sh docker/bootstrap.sh
# setup.sh installs the Mesa EGL packages itself when they are missing (it runs as root here).
RUN RHYME_SKIP_BROWSER=1 bash scripts/setup.sh && rm -rf /var/lib/apt/lists/*  # no browser: the image serves, it runs no page test

# Non-root: the volumes' mount points belong to the service user (named volumes copy this).
RUN useradd --create-home --uid 10001 rhyme && mkdir -p /models /store && chown rhyme:rhyme /models /store
USER rhyme
# numba caches compiled kernels beside the sources unless told otherwise (/app is not writable).
ENV PATH=/app/.venv/bin:$PATH \
    NUMBA_CACHE_DIR=/home/rhyme/.cache/numba

EXPOSE 8000
CMD ["/app/.venv/bin/rhyme", "serve", "--host", "0.0.0.0", "--port", "8000", "--store", "/store/default"]
