# Trials: populations, manifests, plans, the local pool and Slurm script, aggregates.
sonospine_add_test(test_trial SOURCES test_population.cpp test_manifest.cpp test_trial_results.cpp
                   LIBS sonospine::trial)
if(TARGET sonospine AND Python3_Interpreter_FOUND)
  # sonospine trial end to end on short scans: per-run figures equal each
  # summary.json, a killed trial resumes without rerunning finished runs,
  # bad manifests exit 2 before any run, --backend slurm --dry-run.
  add_test(NAME trial_cli
           COMMAND ${Python3_EXECUTABLE} ${CMAKE_CURRENT_SOURCE_DIR}/check_trial_cli.py $<TARGET_FILE:sonospine>
                   ${CMAKE_CURRENT_BINARY_DIR}/trial_cli)
  set_tests_properties(trial_cli PROPERTIES TIMEOUT 600)
endif()
