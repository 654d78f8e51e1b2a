# sonospine trial --backend slurm end to end: a one-node Slurm cluster on this
# machine (scripts/slurm-local.sh), a two-scan array job, the collected results.
# Needs root and the slurm-wlm and munge packages (scripts/install-deps.sh); it
# fails without them. Run alone with: ctest -L slurm
if(TARGET sonospine)
  add_test(NAME slurm.trial_array
           COMMAND ${CMAKE_CURRENT_SOURCE_DIR}/slurm_trial_test.sh $<TARGET_FILE:sonospine> ${PROJECT_SOURCE_DIR})
  set_tests_properties(slurm.trial_array PROPERTIES TIMEOUT 600 RUN_SERIAL TRUE LABELS slurm)
endif()
