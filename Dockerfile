# The auvrig image: target daemon and host tool (docker-compose.yml runs both).
FROM python:3.11-slim
WORKDIR /opt/auvrig
COPY pyproject.toml README.md ./
COPY shared shared
COPY target target
COPY drivers drivers
COPY host host
RUN pip install --no-cache-dir .
ENTRYPOINT ["auvrig"]
