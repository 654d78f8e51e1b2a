# sim stage: targets are added here.
