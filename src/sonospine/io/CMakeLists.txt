# io stage: targets are added here.
