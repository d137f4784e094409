# nrd on a companion computer or in CI.
#   docker build -t nrd .
#   docker run --rm nrd                                        # flies the built-in sitl_mock (the README's main job)
#   docker run --rm --network host nrd fly --connect udpin:0.0.0.0:14540 --traj lemniscate
FROM python:3.11-slim
WORKDIR /opt/nrd
COPY pyproject.toml README.md ./
COPY nrd ./nrd
COPY sitl_mock ./sitl_mock
COPY configs ./configs
RUN pip install --no-cache-dir -e .
ENTRYPOINT ["nrd"]
CMD ["fly", "--traj", "lemniscate"]
