# Production-shaped FlightMargin: API + dashboard, PostgreSQL, Redis, a job worker, one simulated vehicle.
# Start: FLIGHTMARGIN_API_TOKEN=... docker compose up --build ; dashboard on http://localhost:8000/

x-app-env: &app-env
  DATABASE_URL: postgresql+psycopg://flightmargin:${POSTGRES_PASSWORD:-flightmargin}@db:5432/flightmargin
  REDIS_URL: redis://redis:6379/0
  FLIGHTMARGIN_API_TOKEN: ${FLIGHTMARGIN_API_TOKEN:-}
  FLIGHTMARGIN_CORS_ORIGINS: ${FLIGHTMARGIN_CORS_ORIGINS:-}
  FLIGHTMARGIN_UPLOAD_LIMIT_BYTES: ${FLIGHTMARGIN_UPLOAD_LIMIT_BYTES:-67108864}

services:
  db:
    image: postgres:15
    restart: unless-stopped
    environment:
      POSTGRES_USER: flightmargin
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-flightmargin}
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
    depends_on:
      app:
        condition: service_healthy

  # One simulated hexarotor. It shares the app's network namespace, so its MAVLink stays on
  # 127.0.0.1 (the simulator refuses other addresses); connect it from the dashboard or with
  # POST /api/vehicles/{id}/connect {"url": "udpin://127.0.0.1:14550"}.
  vehicle:
    image: flightmargin:latest
    restart: unless-stopped
    network_mode: "service:app"
    command:
      - flightmargin
      - sim
      - missions/PX4-Autopilot__MC_mission_box.plan
      - --url
      - udpout:127.0.0.1:14550
      - --speedup
      - "1"
    depends_on:
      app:
        condition: service_healthy

volumes:
  pgdata:
