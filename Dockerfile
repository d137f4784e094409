# nrd in a container: multi-stage (compilers only in the builder), run as the unprivileged user nrd (uid 10001).
#   docker buildx build --platform linux/arm64,linux/amd64 -t nrd .    # both platforms (a Pi 4/5 and a PC)
#   docker build -t nrd .                                                # this machine's platform only
#   docker run --rm nrd                                                  # flies the embedded sitl_mock (lemniscate)
#   docker run --rm nrd fly --traj hover --duration 3 --json             # a short hover, one JSON summary
#   docker run --device /dev/ttyAMA0 --group-add dialout nrd serve --connect /dev/ttyAMA0:921600
#                                                                        # the service on the Pixhawk's TELEM2 port
#   docker run -v /run/nrd:/run/nrd ... nrd serve --socket /run/nrd/ctl.sock ...
#                                                                        # the control socket, seen by the host's
#                                                                        # `nrd ctl --socket /run/nrd/ctl.sock`
#                                                                        # (the host dir writable by uid 10001)
# The install is editable (pip install -e): configs/ must sit beside the package (nrd/app/config.py CONFIGS_DIR),
# so both stages keep the same paths, /opt/nrd/src and /opt/nrd/venv.

FROM python:3.11-slim-bookworm AS builder
# an arm64 build may have to compile wheels that PyPI lacks for it
RUN apt-get update \
    && apt-get install -y --no-install-recommends build-essential \
    && rm -rf /var/lib/apt/lists/*
RUN python -m venv /opt/nrd/venv
ENV PATH=/opt/nrd/venv/bin:$PATH
COPY pyproject.toml README.md /opt/nrd/src/
COPY nrd /opt/nrd/src/nrd
COPY sitl_mock /opt/nrd/src/sitl_mock
COPY configs /opt/nrd/src/configs
RUN pip install --no-cache-dir -e /opt/nrd/src \
    && python -m compileall -q /opt/nrd/src/nrd /opt/nrd/src/sitl_mock
# (compiled here: the runtime user cannot write __pycache__ into the root-owned source tree)

FROM python:3.11-slim-bookworm
COPY --from=builder /opt/nrd /opt/nrd
# nrd: uid 10001 (above any host account), in dialout for the serial port (`--group-add dialout` on the host side);
# its home and working directory /var/lib/nrd holds the flight logs (runs/); /run/nrd the control socket
RUN useradd --uid 10001 --user-group --groups dialout --home-dir /var/lib/nrd --no-create-home \
        --shell /usr/sbin/nologin nrd \
    && install -d -o nrd -g nrd -m 0750 /var/lib/nrd /run/nrd
ENV PATH=/opt/nrd/venv/bin:$PATH \
    PYTHONUNBUFFERED=1
USER nrd
WORKDIR /var/lib/nrd
ENTRYPOINT ["nrd"]
CMD ["fly", "--traj", "lemniscate"]
