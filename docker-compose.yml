# Redis, the API and scalable workers sharing one storage volume:
#   docker compose up --build --scale worker=4
# Or with the jobs in an S3 bucket of the `seaweedfs` service instead (the `s3` profile; nothing shared by path):
#   SHAPE_TRANSFER_STORAGE=s3 docker compose --profile s3 up --build --scale worker=4
# The API binds 0.0.0.0 inside its container, so set API keys before publishing the port beyond loopback:
#   SHAPE_TRANSFER_API_KEYS=key1,key2 docker compose up
name: shape-transfer

x-settings: &settings
  SHAPE_TRANSFER_REDIS_URL: redis://redis:6379/0
  SHAPE_TRANSFER_STORAGE_DIR: /data
  SHAPE_TRANSFER_STORAGE: ${SHAPE_TRANSFER_STORAGE:-local}
  SHAPE_TRANSFER_S3_ENDPOINT_URL: ${SHAPE_TRANSFER_S3_ENDPOINT_URL:-http://seaweedfs:8333}
  SHAPE_TRANSFER_S3_BUCKET: ${SHAPE_TRANSFER_S3_BUCKET:-shape-transfer}
  SHAPE_TRANSFER_S3_ACCESS_KEY_ID: ${SHAPE_TRANSFER_S3_ACCESS_KEY_ID:-shape-transfer}
  SHAPE_TRANSFER_S3_SECRET_ACCESS_KEY: ${SHAPE_TRANSFER_S3_SECRET_ACCESS_KEY:-change-me-shape-transfer}
  SHAPE_TRANSFER_API_KEYS: ${SHAPE_TRANSFER_API_KEYS:-}
  SHAPE_TRANSFER_RETRIES: ${SHAPE_TRANSFER_RETRIES:-1}
  SHAPE_TRANSFER_JOB_TIMEOUT_S: ${SHAPE_TRANSFER_JOB_TIMEOUT_S:-3600}

services:
  redis:
    image: redis:7-alpine
    command: ["redis-server", "--appendonly", "yes"]
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10
    restart: unless-stopped

  # SeaweedFS (master, volume, filer and S3 gateway in one process), only with --profile s3; its one identity is
  # the keys above. No published port: only the API and the workers reach it, on the compose network.
  seaweedfs:
    image: chrislusf/seaweedfs:4.48
    profiles: ["s3"]
    command: ["server", "-dir=/data", "-ip=seaweedfs", "-ip.bind=0.0.0.0", "-s3", "-s3.port=8333",
              "-volume.max=0", "-master.volumeSizeLimitMB=1024"]
    environment:
      AWS_ACCESS_KEY_ID: ${SHAPE_TRANSFER_S3_ACCESS_KEY_ID:-shape-transfer}
      AWS_SECRET_ACCESS_KEY: ${SHAPE_TRANSFER_S3_SECRET_ACCESS_KEY:-change-me-shape-transfer}
    volumes:
      - objects:/data
    restart: unless-stopped

  api:
    build: .
    image: shape-transfer:latest
    environment: *settings
    ports:
      - "127.0.0.1:8000:8000"
    volumes:
      - storage:/data
    depends_on:
      redis:
        condition: service_healthy
      seaweedfs:  # with the s3 profile; an API that starts before its S3 gateway answers exits and is restarted
        condition: service_started
        required: false
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz')"]
      interval: 10s
      timeout: 5s
      retries: 5
    restart: unless-stopped

  worker:
    image: shape-transfer:latest
    command: ["python", "-m", "worker"]
    environment: *settings
    volumes:
      - storage:/data
    depends_on:
      redis:
        condition: service_healthy
      api:
        condition: service_started
    # SIGTERM lets the current job finish (RQ warm shutdown); past this grace it is killed and retried elsewhere
    stop_grace_period: 2m
    restart: unless-stopped

volumes:
  storage:
  redis-data:
  objects:
