# nrd on a companion computer or in CI: `docker build -t nrd .`
# then e.g. `docker run --rm --network host nrd bench controller`.
FROM python:3.11-slim
WORKDIR /opt/nrd
COPY pyproject.toml README.md ./
COPY nrd ./nrd
COPY sitl_mock ./sitl_mock
COPY configs ./configs
RUN pip install --no-cache-dir .
ENTRYPOINT ["nrd"]
CMD ["--help"]
