# FlightMargin: the API server, its job worker and the simulated vehicle share this image.
FROM python:3.11-slim

ENV PYTHONUNBUFFERED=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    PIP_NO_CACHE_DIR=1 \
    FLIGHTMARGIN_DATA_DIR=/var/lib/flightmargin

WORKDIR /srv/flightmargin
COPY pyproject.toml README.md ./
COPY app ./app
COPY migrations ./migrations
COPY frontend ./frontend
COPY alembic.ini ./
RUN pip install . && useradd --system --home-dir /var/lib/flightmargin --create-home flightmargin
COPY tests/data/missions ./missions

USER flightmargin
EXPOSE 8000
HEALTHCHECK --interval=10s --timeout=3s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/api/health', timeout=2).status == 200 else 1)"
CMD ["flightmargin", "serve", "--host", "0.0.0.0", "--port", "8000"]
