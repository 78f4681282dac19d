# Controller (one per orthosis) and the simulated EPOS: no console, no database.
FROM python:3.11-slim-bookworm
WORKDIR /app
COPY pyproject.toml README.md ./
COPY controller/ controller/
COPY backend/ backend/
COPY bench/ bench/
COPY launcher/ launcher/
RUN pip install --no-cache-dir .
CMD ["genu", "controller"]
