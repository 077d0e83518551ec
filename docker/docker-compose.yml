# RHyME as a compose stack (run from the repository root):
#
#   docker compose -f docker/docker-compose.yml up --build
#
# `bootstrap` builds the demo models into the `models` volume the first time (rhyme
# reproduce --preset demo, about 12 minutes on 2 cores: the same set as scripts/serve.sh)
# and seeds the `store` volume; `api` then serves them on http://localhost:8000 (docs at /docs).
name: rhyme

x-image: &image
  image: rhyme:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile

services:
  bootstrap:
    <<: *image
    command: ["bash", "/app/docker/bootstrap.sh"]
    environment:
      MODELS: /models/demo
      STORE: /store
      DEMONSTRATOR: ${RHYME_DEMONSTRATOR:-sphere-easy}
    volumes:
      - models:/models
      - store:/store
    restart: "no"

  api:
    <<: *image
    depends_on:
      bootstrap:
        condition: service_completed_successfully
    command:
      - /app/.venv/bin/rhyme
      - serve
      - --host
      - 0.0.0.0
      - --port
      - "8000"
      - --manifest
      - /models/demo/manifest.json
      - --demonstrator
      - ${RHYME_DEMONSTRATOR:-sphere-easy}
      - --mode
      - ${RHYME_MODE:-rhyme-ot}
      - --store
      - /store/${RHYME_DEMONSTRATOR:-sphere-easy}
    environment:
      RHYME_API_TOKEN: ${RHYME_API_TOKEN:-}
      RHYME_SESSION_TTL_S: ${RHYME_SESSION_TTL_S:-300}
    ports:
      - "${RHYME_PORT:-8000}:8000"
    volumes:
      - models:/models:ro
      - store:/store
    healthcheck:
      test: ["CMD", "/app/.venv/bin/python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 60s
    restart: unless-stopped

volumes:
  models:
  store:
