# One image for the API and the worker (docker-compose.yml picks the command).

# three.js for the studio page, from the npm registry (package-lock.json); dev tools (the glTF validator) left out
FROM node:20-slim AS web
WORKDIR /web
COPY package.json package-lock.json ./
RUN npm ci --omit=dev --no-audit --no-fund

FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1
# OpenMP runtime for the libigl and scipy wheels
RUN apt-get update && apt-get install -y --no-install-recommends libgomp1 \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml ./
COPY solver ./solver
COPY jobstore ./jobstore
COPY service ./service
COPY worker ./worker
COPY cli ./cli
RUN pip install . && python -c "import solver"  # compiles the numba kernels into the image (their cache)
COPY examples ./examples
# where create_app looks for it (service/../node_modules/three): served at /vendor/three
COPY --from=web /web/node_modules/three ./node_modules/three
COPY openapi ./openapi

RUN useradd --create-home --uid 1000 app && mkdir -p /data && chown app /data
USER app
ENV SHAPE_TRANSFER_STORAGE_DIR=/data SHAPE_TRANSFER_EXAMPLES_DIR=/app/examples
EXPOSE 8000
CMD ["uvicorn", "--factory", "service.app:create_app", "--host", "0.0.0.0", "--port", "8000"]
