# One image for every autochem service (compose.yaml picks the command).
# The base is pinned to an exact tag: the Python and Debian release that the tests run on.
FROM python:3.11.7-slim-bookworm
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 PIP_DISABLE_PIP_VERSION_CHECK=1 MUJOCO_GL=egl
# Mesa for offscreen MuJoCo rendering (EGL, with OSMesa as the fallback).
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libgomp1 \
 && rm -rf /var/lib/apt/lists/*

# The services run as this user; build with the host's ids (compose: AUTOCHEM_UID, AUTOCHEM_GID) and
# what they write to the recordings volume belongs to the host user.
ARG UID=1000
ARG GID=1000
RUN groupadd --gid "${GID}" autochem \
 && useradd --uid "${UID}" --gid "${GID}" --create-home --shell /usr/sbin/nologin autochem \
 && mkdir -p /data /state && chown autochem:autochem /data /state

WORKDIR /app
# Dependencies first, from pyproject.toml alone, so that a change to the sources reuses this layer.
# torch's CPU build by default; TORCH_INDEX=https://pypi.org/simple takes PyPI's CUDA build.
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
COPY pyproject.toml README.md ./
RUN pip install --index-url "${TORCH_INDEX}" torch==2.13.0 \
 && python -c "import tomllib; print('\n'.join(tomllib.load(open('pyproject.toml', 'rb'))['project']['dependencies']))" \
      > /tmp/requirements.txt \
 && pip install -r /tmp/requirements.txt \
 && rm /tmp/requirements.txt

# Then the sources; the project itself installs without touching the dependencies above.
COPY --chown=autochem:autochem schemas ./schemas
COPY --chown=autochem:autochem services ./services
COPY --chown=autochem:autochem recorder ./recorder
COPY --chown=autochem:autochem models ./models
RUN pip install --no-deps . && chown autochem:autochem /app

USER autochem
VOLUME ["/data", "/state"]
EXPOSE 7447
CMD ["python", "-m", "services.router"]
