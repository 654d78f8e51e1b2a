# control stage: targets are added here.
