# One image for both halves of the system: the Avatar (server) and the brain (client).
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
WORKDIR /app

# dependencies first, so that code changes reuse the cached layer
COPY pyproject.toml setup.py README.md ./
RUN mkdir -p protocol server brain config \
    && touch protocol/__init__.py server/__init__.py brain/__init__.py config/__init__.py \
    && pip install --no-cache-dir -e . \
    && rm -rf protocol server brain config

COPY protocol protocol
COPY server server
COPY brain brain
COPY config config
COPY scripts scripts
RUN pip install --no-cache-dir --no-deps -e .

EXPOSE 8000
CMD ["avatar-server", "--settings", "config/virtual.toml", "--host", "0.0.0.0", "--port", "8000"]
