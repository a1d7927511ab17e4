# levelk_sumo in a container, installed exactly as `make install` does.
#   docker build -f docker/Dockerfile -t levelk_sumo .
#   docker run --rm levelk_sumo make test
# sumo-gui on the host's X display (Linux):
#   xhost +local:docker
#   docker run --rm -e DISPLAY=$DISPLAY -v /tmp/.X11-unix:/tmp/.X11-unix levelk_sumo \
#       python -c "import gymnasium as gym, levelk_sumo; e = gym.make('levelk_sumo/Merge-v0', render_mode='human'); e.reset(seed=0); [e.step(4) for _ in range(40)]; e.close()"
FROM python:3.11-slim-bookworm

RUN apt-get update -qq && apt-get install -y -qq --no-install-recommends make git && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/levelk_sumo
COPY . .
# the same target the README and CI use (it installs xvfb and the GL/X libraries for sumo-gui)
RUN make install && rm -rf /var/lib/apt/lists/* /root/.cache/pip
CMD ["make", "smoke"]
