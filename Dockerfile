# One image for every autochem service (compose.yaml picks the command).
FROM python:3.11-slim
ENV PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 MUJOCO_GL=egl
# Mesa for offscreen MuJoCo rendering (EGL, with OSMesa as the fallback).
RUN apt-get update \
 && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri libosmesa6 libgomp1 \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY schemas ./schemas
COPY services ./services
COPY recorder ./recorder
COPY models ./models
# torch==2.13.0 from PyPI is a CUDA build; this image runs on CPU, so take the CPU wheel.
RUN pip install --index-url https://download.pytorch.org/whl/cpu torch==2.13.0 \
 && pip install .
EXPOSE 7447
CMD ["python", "-m", "services.router"]
