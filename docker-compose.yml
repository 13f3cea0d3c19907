# Production-shaped FlightMargin: API + dashboard, PostgreSQL, Redis, a job worker, one simulated vehicle.
# Start: FLIGHTMARGIN_API_TOKEN=... POSTGRES_PASSWORD=... docker compose up --build ; dashboard on
# http://localhost:8000/. Both are required: compose refuses to start without them (no default
# token that leaves the API open, no default database password).

x-app-env: &app-env
  DATABASE_URL: postgresql+psycopg://flightmargin:${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD (the database password)}@db:5432/flightmargin
  REDIS_URL: redis://redis:6379/0
  FLIGHTMARGIN_API_TOKEN: ${FLIGHTMARGIN_API_TOKEN:?set FLIGHTMARGIN_API_TOKEN (the API token)}
  FLIGHTMARGIN_CORS_ORIGINS: ${FLIGHTMARGIN_CORS_ORIGINS:-}
  FLIGHTMARGIN_UPLOAD_LIMIT_BYTES: ${FLIGHTMARGIN_UPLOAD_LIMIT_BYTES:-67108864}

services:
  db:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: flightmargin
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:?set POSTGRES_PASSWORD (the database password)}
      POSTGRES_DB: flightmargin
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U flightmargin -d flightmargin"]
      interval: 5s
      timeout: 3s
      retries: 10

  redis:
    image: redis:7
    restart: unless-stopped
    command: ["redis-server", "--save", "", "--appendonly", "no"]
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]
      interval: 5s
      timeout: 3s
      retries: 10

  app:
    build: .
    image: flightmargin:latest
    restart: unless-stopped
    environment: *app-env
    ports:
      - "8000:8000"
    depends_on:
      db:
        condition: service_healthy
      redis:
        condition: service_healthy

  worker:
    image: flightmargin:latest
    restart: unless-stopped
    command: ["flightmargin", "worker"]
    environment: *app-env
    # the image's check asks the API on :8000, which a worker does not serve: a worker is
    # healthy while it reaches its queue
    healthcheck:
      test: ["CMD", "python", "-c", "import os, redis; redis.Redis.from_url(os.environ['REDIS_URL']).ping()"]
      interval: 10s
      timeout: 3s
      retries: 3
    depends_on:
      app:
        condition: service_healthy

  # One simulated hexarotor. It shares the app's network namespace, so its MAVLink stays on
  # 127.0.0.1 (the simulator refuses other addresses). It first asks the server to listen for
  # the built-in vehicle on udpin://127.0.0.1:14550 (POST /api/vehicles/{id}/connect), then flies.
  vehicle:
    image: flightmargin:latest
    restart: unless-stopped
    network_mode: "service:app"
    healthcheck:
      disable: true  # a simulator serves nothing; the image's API check would never pass
    environment:
      FLIGHTMARGIN_API_TOKEN: ${FLIGHTMARGIN_API_TOKEN:?set FLIGHTMARGIN_API_TOKEN (the API token)}
    command:
      - sh
      - -c
      - >-
        python scripts/connect_vehicle.py http://127.0.0.1:8000 paper-hexarotor
        udpin://127.0.0.1:14550 &&
        exec flightmargin sim missions/MAVSDK__qgroundcontrol_sample.plan
        --url udpout:127.0.0.1:14550 --speedup 1
    depends_on:
      app:
        condition: service_healthy

volumes:
  pgdata:
