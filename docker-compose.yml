# A fleet set-up: a zenohd router, one target, one host, meeting through the router.
#   AUVRIG_ROUTER=tcp/zenohd:7447 docker compose up
# (the embedded default of `make demo` needs none of this: peer mode on loopback).
services:
  zenohd:
    # the router of the Zenoh the project pins (eclipse-zenoh 1.10 in pyproject.toml)
    image: eclipse/zenoh:1.10.2
    command: ["--listen", "tcp/0.0.0.0:7447", "--no-multicast-scouting"]
    ports:
      - "7447:7447"

  target:
    build: .
    image: auvrig:latest
    depends_on:
      zenohd:
        condition: service_started
    # healthy once it answers through the router: the host waits for that, not for a start
    healthcheck:
      test: ["CMD", "auvrig", "--connect", "${AUVRIG_ROUTER:-tcp/zenohd:7447}", "--timeout", "5",
             "status"]
      interval: 5s
      timeout: 10s
      retries: 12
    environment:
      AUVRIG_ROUTER: ${AUVRIG_ROUTER:-tcp/zenohd:7447}
    command: ["target", "serve", "--name", "auv1", "--connect", "${AUVRIG_ROUTER:-tcp/zenohd:7447}",
              "--listen", "tcp/0.0.0.0:7448", "--log-dir", "/logs"]
    volumes:
      - target-logs:/logs

  host:
    build: .
    image: auvrig:latest
    depends_on:
      target:
        condition: service_healthy
    environment:
      AUVRIG_CONNECT: ${AUVRIG_ROUTER:-tcp/zenohd:7447}
      AUVRIG_TARGET: auv1
    command: ["--target", "auv1", "--connect", "${AUVRIG_ROUTER:-tcp/zenohd:7447}",
              "--timeout", "30", "demo", "--remote", "--out", "/out"]
    volumes:
      - ./demo-out:/out

volumes:
  target-logs:
