# imaging stage: targets are added here.
