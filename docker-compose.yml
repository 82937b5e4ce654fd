# GENERATED from archytas/topology.py by `python -m archytas.app.compose --write`; do not edit.
# `python -m archytas.app.compose --check` (and tests/test_compose.py) fail when this file is stale.
#
# One service per bench node, one image, host networking, loopback only.  See docs/compose.md.
#   podman-compose -p archytas build
#   ARCHYTAS_SCENARIO=half-doublet ARCHYTAS_MODE=fast podman-compose -p archytas up -d
# SocketCAN (a host with vcan0): add -f docker-compose.socketcan.yml.
services:
  # Zenoh router (Python, router mode)
  router:
    image: "localhost/archytas:latest"
    build:
      context: "."
      dockerfile: "Dockerfile"
      args:
        BASE: "${ARCHYTAS_BASE_IMAGE:-localhost/bookworm-py}"
    command: ["python", "-m", "archytas.bus.router"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # records every wire into the run folder
  recorder:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "ground_station.recorder"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # IMU + inclinometers on CAN
  imu_can:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "emulators.imu_can"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # GNSS rover receiver, UBX on Zenoh
  gps_receiver:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "emulators.gps_receiver"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # DGPS reference station, RTCM 3 on Zenoh
  reference_station:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "emulators.reference_station"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # navigation computer: wires in, MAVLink out
  nav_computer:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "nav_computer"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # MAVLink GCS monitor and dashboard
  ground_station:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "ground_station"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
  # JSBSim truth and simulation clock
  flight_dynamics:
    image: "localhost/archytas:latest"
    pull_policy: "never"
    command: ["python", "-m", "emulators.flight_dynamics", "--lockstep-nodes", "${ARCHYTAS_LOCKSTEP_NODES-recorder,imu_can,gps_receiver,reference_station,nav_computer}"]
    network_mode: "host"
    restart: "no"
    stop_signal: "SIGINT"
    environment:
      ARCHYTAS_BASE_OBSERVATIONS: "${ARCHYTAS_BASE_OBSERVATIONS:-}"
      ARCHYTAS_DASHBOARD_PORT: "${ARCHYTAS_DASHBOARD_PORT:-8765}"
      ARCHYTAS_DURATION_S: "${ARCHYTAS_DURATION_S:-}"
      ARCHYTAS_ESTIMATOR: "${ARCHYTAS_ESTIMATOR:-}"
      ARCHYTAS_GNSS_BRIDGE: "${ARCHYTAS_GNSS_BRIDGE:-}"
      ARCHYTAS_GNSS_LISTEN: "${ARCHYTAS_GNSS_LISTEN:-}"
      ARCHYTAS_IMU_GRADE: "${ARCHYTAS_IMU_GRADE:-}"
      ARCHYTAS_MAVLINK_PORT: "${ARCHYTAS_MAVLINK_PORT:-14550}"
      ARCHYTAS_MODE: "${ARCHYTAS_MODE:-realtime}"
      ARCHYTAS_PROFILE: "${ARCHYTAS_PROFILE:-}"
      ARCHYTAS_RUN_DIR: "/runs/${ARCHYTAS_RUN_NAME:-compose}"
      ARCHYTAS_SCENARIO: "${ARCHYTAS_SCENARIO:-approach}"
      ARCHYTAS_SEED: "${ARCHYTAS_SEED:-}"
      ARCHYTAS_ZENOH: "${ARCHYTAS_ZENOH:-tcp/127.0.0.1:7447}"
      CAN_CHANNEL: "${CAN_CHANNEL:-}"
      CAN_INTERFACE: "${CAN_INTERFACE:-archytas_loopback}"
    volumes: ["${ARCHYTAS_RUNS:-./runs}:/runs"]
