# One image for both halves of the system: the Avatar (avatar-server) and the brain (brain).
#
# It installs offline from a wheelhouse in build/wheels: `python scripts/build_image.py` makes
# the wheelhouse and builds the image (docs/compose.md). BASE is any image with Python 3.11 and
# its venv module: python:3.11-slim from a registry by default; `build_image.py --local-base`
# passes a Debian made by debootstrap where no registry is reachable.
ARG BASE=python:3.11-slim

# --- the dependencies in a virtual environment: reused until the wheelhouse changes ---
FROM ${BASE} AS deps
COPY build/wheels /wheels
RUN python3 -m venv /opt/venv \
    && /opt/venv/bin/pip install --no-cache-dir --no-index /wheels/*.whl

# --- the project in a folder of its own (/app, laid out as the repository: its config/ beside
# the packages), so that a change of code leaves the venv's layer be ---
FROM deps AS app
COPY pyproject.toml setup.py README.md /src/
COPY protocol /src/protocol
COPY server /src/server
COPY brain /src/brain
COPY config /src/config
RUN /opt/venv/bin/pip install --no-cache-dir --no-index --no-deps --no-build-isolation \
        --target /app /src \
    && PYTHONPATH=/app /opt/venv/bin/pip check

# --- the image: the venv, the project, the settings and scenarios, a user without privileges ---
FROM ${BASE}
ENV PATH=/app/bin:/opt/venv/bin:$PATH PYTHONPATH=/app \
    PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 MPLBACKEND=Agg
# uid 10001: no user of the host's by chance; /app/out is where the brain writes its figures
RUN useradd --uid 10001 --user-group --create-home --home-dir /home/avatar \
        --shell /usr/sbin/nologin avatar \
    && mkdir -p /app/out && chown avatar:avatar /app/out
COPY --from=deps /opt/venv /opt/venv
COPY --from=app /app /app
COPY config /app/config
COPY scripts/docker-entrypoint.py /app/docker-entrypoint.py
COPY scripts/warm_kernels.py /app/warm_kernels.py
WORKDIR /app
USER avatar
# the brain's numba kernels compiled once, here, into the user's cache (~/.cache/numba; /app
# is not the user's to write): every container then plans at once, not after 1-2 min of
# compilation (the cache is for this machine's CPU; on another, numba compiles again)
RUN python /app/warm_kernels.py
EXPOSE 8000
# the Avatar answers /v1/health on its port ($AVATAR_PORT, 8000 by default); the brain's
# container (same image) turns this off in docker-compose.yml
HEALTHCHECK --interval=2s --timeout=3s --start-period=10s --retries=30 \
    CMD python -c "import os, sys, urllib.request; port = os.environ.get('AVATAR_PORT', '8000'); \
sys.exit(urllib.request.urlopen(f'http://127.0.0.1:{port}/v1/health', timeout=2).status != 200)"
ENTRYPOINT ["python", "/app/docker-entrypoint.py"]
CMD ["avatar-server", "--settings", "config/virtual.toml", "--host", "127.0.0.1", \
     "--port", "8000"]
