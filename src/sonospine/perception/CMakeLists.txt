# perception stage: targets are added here.
