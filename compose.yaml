# autochem: the whole system. With Docker: `docker compose up --build`; with a GPU for the planner:
# `docker compose --profile gpu up --build --scale planner=0` (planner-gpu replaces planner).
# Without Docker: `autochem up` starts the same services from this file as local processes
# (endpoints rewritten to 127.0.0.1, volumes to local folders). This file is the only list of
# services; tests parse it and run its commands.
# Every link is mutual TLS, each service known by its certificate (./certs, mounted at /certs;
# `python -m services.certs` creates them, the launcher does on its first run), and the router
# enforces the access control of services/router/acl.py (docs/operations.md#security).
#
# A value written ${VAR:-default} takes VAR from the shell that runs compose (or the launcher) when
# it is set there; a plain value (the endpoints: the container network's) always stands.
name: autochem

x-build: &build
  context: .
  args:
    # the user the services run as: recordings in ./recordings belong to the host user that built it
    UID: ${AUTOCHEM_UID:-1000}
    GID: ${AUTOCHEM_GID:-1000}

x-autochem: &autochem
  image: autochem:latest
  build: *build
  restart: unless-stopped
  depends_on:
    router:
      condition: service_healthy
  volumes:
    - ./certs:/certs:ro

x-env: &env
  AUTOCHEM_ZENOH_ENDPOINT: tls/router:7447
  AUTOCHEM_CERTS_DIR: /certs
  AUTOCHEM_BUS_ROOT: ${AUTOCHEM_BUS_ROOT:-lab}
  AUTOCHEM_LOG_LEVEL: ${AUTOCHEM_LOG_LEVEL:-INFO}
  AUTOCHEM_CONNECT_TIMEOUT_S: ${AUTOCHEM_CONNECT_TIMEOUT_S:-60}
  # services share a few cores: one torch/OpenMP thread each
  OMP_NUM_THREADS: ${OMP_NUM_THREADS:-1}
  MUJOCO_GL: ${MUJOCO_GL:-egl}

x-health: &health
  interval: 5s
  timeout: 4s
  retries: 12
  start_period: 5s

services:
  router:
    image: autochem:latest
    build: *build
    command: ["python", "-m", "services.router"]
    environment:
      # every interface of the container, for the other services; the host publishes it on loopback
      AUTOCHEM_ROUTER_LISTEN: tls/0.0.0.0:7447
      AUTOCHEM_ZENOH_ENDPOINT: tls/127.0.0.1:7447  # what its healthcheck probes
      AUTOCHEM_CERTS_DIR: /certs
    volumes:
      - ./certs:/certs:ro
    ports:
      # 127.0.0.1 unless AUTOCHEM_ROUTER_PUBLISH names an address of the host (0.0.0.0: all of them)
      - "${AUTOCHEM_ROUTER_PUBLISH:-127.0.0.1}:7447:7447"
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "router"]
    restart: unless-stopped

  recorder:
    <<: *autochem
    command: ["python", "-m", "recorder", "record", "--out", "/data/run-%Y%m%d-%H%M%S.mcap"]
    environment:
      <<: *env
    volumes:
      - ./recordings:/data
      - ./certs:/certs:ro
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "recorder", "--liveliness"]

  heartbeat:
    <<: *autochem
    command: ["python", "-m", "services.heartbeat"]
    environment:
      <<: *env
      AUTOCHEM_HEARTBEAT_HZ: ${AUTOCHEM_HEARTBEAT_HZ:-1}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "heartbeat"]

  llm:
    <<: *autochem
    command: ["python", "-m", "services.llm"]
    environment:
      <<: *env
      AUTOCHEM_LLM_BACKEND: ${AUTOCHEM_LLM_BACKEND:-minilm}
      HF_HUB_OFFLINE: "1"
      AUTOCHEM_LLM_OPENAI_API_KEY:  # no value: the launcher's (or the shell's) passes through, to llm only
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "llm"]

  sim:
    <<: *autochem
    command: ["python", "-m", "services.sim"]
    environment:
      <<: *env
      AUTOCHEM_SIM_RTF: ${AUTOCHEM_SIM_RTF:-1}
      AUTOCHEM_SIM_CAMERA_HZ: ${AUTOCHEM_SIM_CAMERA_HZ:-5}
      LP_NUM_THREADS: ${LP_NUM_THREADS:-1}  # Mesa's llvmpipe renders on one thread: the services share the cores
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "sim"]

  # the lab as Foxglove messages (images, transforms, scene, logs, plots) on lab/viz/*, so that
  # recordings and the live view (python -m services.viewer) show it in Foxglove and Lichtblick
  viz:
    <<: *autochem
    command: ["python", "-m", "services.viz"]
    environment:
      <<: *env
      AUTOCHEM_VIZ_TF_HZ: "20"
      AUTOCHEM_VIZ_IMAGE_FORMAT: jpeg
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "viz"]

  perception:
    <<: *autochem
    command: ["python", "-m", "services.perception"]
    environment:
      <<: *env
      AUTOCHEM_PERCEPTION_CALIBRATION: models/camera_calibration.json
      AUTOCHEM_PERCEPTION_FUSION: ${AUTOCHEM_PERCEPTION_FUSION:-reprojection}
      AUTOCHEM_PERCEPTION_INFLATE_M: ${AUTOCHEM_PERCEPTION_INFLATE_M:-0.01}
      AUTOCHEM_PERCEPTION_FRAME_WAIT_S: ${AUTOCHEM_PERCEPTION_FRAME_WAIT_S:-3}
      AUTOCHEM_PERCEPTION_CAPTURE: ${AUTOCHEM_PERCEPTION_CAPTURE:-1}
    depends_on:
      router:
        condition: service_healthy
      sim:
        condition: service_healthy
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "perception"]

  planner: &planner
    <<: *autochem
    command: ["python", "-m", "services.planner"]
    environment:
      <<: *env
      AUTOCHEM_PLANNER_DEVICE: ${AUTOCHEM_PLANNER_DEVICE:-auto}
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "planner"]

  # The planner on a GPU: `docker compose --profile gpu up --build --scale planner=0`. Its image has
  # torch's CUDA build (PyPI's); the host needs the NVIDIA Container Toolkit. It serves the same keys
  # as planner, so only one of the two may run.
  planner-gpu:
    <<: *planner
    profiles: ["gpu"]
    image: autochem:gpu
    build:
      <<: *build
      args:
        UID: ${AUTOCHEM_UID:-1000}
        GID: ${AUTOCHEM_GID:-1000}
        TORCH_INDEX: https://pypi.org/simple
    environment:
      <<: *env
      AUTOCHEM_PLANNER_DEVICE: cuda
    deploy:
      resources:
        reservations:
          devices:
            - driver: nvidia
              count: 1
              capabilities: [gpu]

  skills:
    <<: *autochem
    command: ["python", "-m", "services.skills"]
    environment:
      <<: *env
    depends_on:
      router:
        condition: service_healthy
      sim:
        condition: service_healthy
      perception:
        condition: service_healthy
      planner:
        condition: service_healthy
      planner-gpu:
        condition: service_healthy
        required: false
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "skills"]

  executive:
    <<: *autochem
    command: ["python", "-m", "services.executive"]
    environment:
      <<: *env
      # what it committed (runs, notebook entries), kept across a restart
      AUTOCHEM_EXECUTIVE_JOURNAL: /state/executive.jsonl
    volumes:
      - ./state:/state
      - ./certs:/certs:ro
    depends_on:
      router:
        condition: service_healthy
      llm:
        condition: service_healthy
      perception:
        condition: service_healthy
      planner:
        condition: service_healthy
      planner-gpu:
        condition: service_healthy
        required: false
      skills:
        condition: service_healthy
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "executive"]
