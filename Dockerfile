# FlightMargin: the API server, its job worker and the simulated vehicle share this image.
# Two stages: wheels are built from the pinned lock file, then only they are installed in a
# clean runtime image (no compiler, no source tree: migrations and the dashboard travel inside
# the package, app/_bundled/). Refresh the lock with `python scripts/lock.py`.
ARG PYTHON_IMAGE=python:3.11.11-slim-bookworm

FROM ${PYTHON_IMAGE} AS build
ENV PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_CACHE_DIR=1
WORKDIR /src
COPY pyproject.toml setup.py README.md requirements.lock ./
COPY app ./app
COPY migrations ./migrations
COPY frontend ./frontend
RUN pip wheel --wheel-dir /wheels -r requirements.lock \
    && pip wheel --no-deps --wheel-dir /wheels .

FROM ${PYTHON_IMAGE}
ENV PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    FLIGHTMARGIN_DATA_DIR=/var/lib/flightmargin
COPY --from=build /wheels /wheels
COPY requirements.lock /tmp/requirements.lock
RUN pip install --no-index --find-links /wheels -r /tmp/requirements.lock \
    && pip install --no-index --no-deps /wheels/flightmargin-*.whl \
    && rm -rf /wheels /tmp/requirements.lock \
    && useradd --system --home-dir /var/lib/flightmargin --create-home flightmargin
WORKDIR /srv/flightmargin
COPY tests/data/missions ./missions
COPY scripts/connect_vehicle.py ./scripts/

USER flightmargin
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2).status == 200 else 1)"
CMD ["flightmargin", "serve", "--host", "0.0.0.0", "--port", "8000"]
