# levelk_sumo in a container, installed exactly as `make install` does.
#   docker build -f docker/Dockerfile -t levelk_sumo .
#   docker run --rm levelk_sumo make test
# sumo-gui on the host's X display (Linux):
#   xhost +local:docker
#   docker run --rm -e DISPLAY=$DISPLAY -v /tmp/.X11-unix:/tmp/.X11-unix levelk_sumo \
#       python -c "import gymnasium as gym, levelk_sumo; e = gym.make('levelk_sumo/Merge-v0', render_mode='human'); e.reset(seed=0); [e.step(4) for _ in range(40)]; e.close()"
# replay recorded episodes in sumo-gui on the host display (recordings in a host folder; see docker/README.md):
#   docker run --rm -it -e DISPLAY=$DISPLAY -v /tmp/.X11-unix:/tmp/.X11-unix -v $PWD/recordings:/opt/levelk_sumo/recordings \
#       levelk_sumo make replay RECORDING=recordings/seed_13 ARGS=--keep-open
# no display at all: a screenshot under Xvfb (installed by `make install`):
#   docker run --rm -v $PWD/recordings:/opt/levelk_sumo/recordings levelk_sumo sh -c 'Xvfb :99 -screen 0 1280x720x24 & \
#       sleep 1; DISPLAY=:99 make replay RECORDING=recordings/seed_13 ARGS="--screenshot recordings/seed_13.png"'
FROM python:3.11-slim-bookworm

RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/levelk_sumo
COPY . .
# the same target the README and CI use (it installs xvfb and the GL/X libraries for sumo-gui)
RUN make install && rm -rf /var/lib/apt/lists/* /root/.cache/pip
CMD ["make", "smoke"]
