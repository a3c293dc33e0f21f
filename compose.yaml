# autochem: the whole system. With Docker: `docker compose up --build`.
# Without Docker: `python -m services up` starts the same services from this file as local
# processes (endpoints rewritten to 127.0.0.1, volumes to local folders). This file is the only
# list of services; tests parse it and run its commands.
name: autochem

x-autochem: &autochem
  image: autochem:latest
  build: .
  restart: unless-stopped
  depends_on:
    router:
      condition: service_healthy

x-env: &env
  AUTOCHEM_ZENOH_ENDPOINT: tcp/router:7447
  AUTOCHEM_BUS_ROOT: lab
  AUTOCHEM_LOG_LEVEL: INFO
  AUTOCHEM_CONNECT_TIMEOUT_S: "60"
  # services share a few cores: one torch/OpenMP thread each (see DEPENDENCIES.md, torch)
  OMP_NUM_THREADS: "1"
  MUJOCO_GL: egl

x-health: &health
  interval: 5s
  timeout: 4s
  retries: 12
  start_period: 5s

services:
  router:
    image: autochem:latest
    build: .
    command: ["python", "-m", "services.router"]
    environment:
      AUTOCHEM_ROUTER_LISTEN: tcp/0.0.0.0:7447
      AUTOCHEM_ZENOH_ENDPOINT: tcp/127.0.0.1:7447  # what its healthcheck probes
    ports:
      - "7447:7447"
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
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "recorder", "--liveliness"]

  heartbeat:
    <<: *autochem
    command: ["python", "-m", "services.heartbeat"]
    environment:
      <<: *env
      AUTOCHEM_HEARTBEAT_HZ: "1"
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "heartbeat"]

  llm:
    <<: *autochem
    command: ["python", "-m", "services.llm"]
    environment:
      <<: *env
      AUTOCHEM_LLM_BACKEND: minilm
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
      AUTOCHEM_SIM_RTF: "1"
      AUTOCHEM_SIM_CAMERA_HZ: "5"
      LP_NUM_THREADS: "1"  # llvmpipe on one thread (DEPENDENCIES, MuJoCo)
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "sim"]

  perception:
    <<: *autochem
    command: ["python", "-m", "services.perception"]
    environment:
      <<: *env
      AUTOCHEM_PERCEPTION_CALIBRATION: models/camera_calibration.json
      AUTOCHEM_PERCEPTION_FUSION: reprojection
      AUTOCHEM_PERCEPTION_INFLATE_M: "0.01"
      AUTOCHEM_PERCEPTION_FRAME_WAIT_S: "3"
      AUTOCHEM_PERCEPTION_CAPTURE: "1"
    depends_on:
      router:
        condition: service_healthy
      sim:
        condition: service_healthy
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "perception"]

  planner:
    <<: *autochem
    command: ["python", "-m", "services.planner"]
    environment:
      <<: *env
      AUTOCHEM_PLANNER_DEVICE: auto
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "planner"]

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
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "skills"]

  executive:
    <<: *autochem
    command: ["python", "-m", "services.executive"]
    environment:
      <<: *env
    depends_on:
      router:
        condition: service_healthy
      llm:
        condition: service_healthy
      perception:
        condition: service_healthy
      planner:
        condition: service_healthy
      skills:
        condition: service_healthy
    healthcheck:
      <<: *health
      test: ["CMD", "python", "-m", "services.probe", "executive"]
