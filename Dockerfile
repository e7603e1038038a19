# The auvrig image: target daemon and host tool (docker-compose.yml runs both).
# tests/test_image.py lays out exactly what this copies, runs its RUN steps in a fresh
# venv and the commands docker-compose.yml gives each service: keep the three in step.
FROM python:3.11-slim
WORKDIR /opt/auvrig
COPY pyproject.toml README.md LICENSE ./
COPY auvrig auvrig
COPY shared shared
COPY target target
COPY drivers drivers
COPY host host
# The Dask extra: the README starts campaign workers in this image (dask-worker).
RUN pip install --no-cache-dir ".[dask]"
ENTRYPOINT ["auvrig"]
