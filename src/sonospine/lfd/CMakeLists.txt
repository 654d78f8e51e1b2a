# lfd stage: targets are added here.
