# scan stage: targets are added here.
