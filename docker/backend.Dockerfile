# Backend: API, recorder, console (built here) and the 3D view.
FROM node:20-bookworm-slim AS console
WORKDIR /src/frontend
COPY frontend/package.json frontend/package-lock.json ./
RUN npm ci --no-audit --no-fund
COPY frontend/ ./
RUN npm run build

FROM python:3.11-slim-bookworm
WORKDIR /app
COPY pyproject.toml README.md ./
COPY controller/ controller/
COPY backend/ backend/
COPY bench/ bench/
COPY launcher/ launcher/
COPY migrations/ migrations/
RUN pip install --no-cache-dir .
COPY --from=console /src/frontend/dist frontend/dist
ENV GENU_DB_PATH=/data/genu.sqlite GENU_FRONTEND_DIST=/app/frontend/dist
VOLUME /data
CMD ["genu", "serve"]
