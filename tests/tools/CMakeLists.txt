# End-to-end checks of the sulvio CLI.
add_test(NAME cli.help COMMAND sulvio --help)
add_test(NAME cli.eval.help COMMAND sulvio eval --help)
set_tests_properties(cli.eval.help PROPERTIES PASS_REGULAR_EXPRESSION "--max-diff[^\n]*0.01")

# A missing file is reported by name, with a non-zero exit code.
add_test(NAME cli.eval.missing_file COMMAND sulvio eval --gt ${PROJECT_SOURCE_DIR}/data/nope.txt
         --est ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_easy/groundtruth_vicon2gt.csv)
set_tests_properties(cli.eval.missing_file PROPERTIES WILL_FAIL TRUE)

# sulvio eval against an independent numpy implementation of evo's definitions, on real EuRoC
# trajectories: the OpenVINS vicon2gt re-estimate of V1_01 and ORB-SLAM3's cam0 ground truth, both
# against the official V1_01 ground truth.
find_program(SULVIO_SYSTEM_PYTHON NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
set(V101 ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_easy)
foreach(align none se3 sim3 posyaw)
  add_test(NAME cli.eval.reference.vicon2gt.${align}
           COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/../reference/check_eval.py
                   --sulvio $<TARGET_FILE:sulvio> --gt ${V101}/groundtruth_official.txt
                   --est ${V101}/groundtruth_vicon2gt.csv --align ${align})
endforeach()
foreach(align se3 posyaw)
  add_test(NAME cli.eval.reference.cam0.${align}
           COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/../reference/check_eval.py
                   --sulvio $<TARGET_FILE:sulvio> --gt ${V101}/groundtruth_cam0_orbslam3.csv
                   --est ${V101}/groundtruth_official.txt --align ${align} --max-diff 0.005)
endforeach()

# The solver benchmark on the bundled BAL subset: same final cost as Ceres after 3 iterations, JSON
# with the documented keys.
add_test(NAME cli.bench_solver.bal_subset
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_bench_solver.py $<TARGET_FILE:sulvio>
                 ${PROJECT_SOURCE_DIR}/data/bal/bal-ladybug-problem-49-7776-pre-shrink-1800.txt)
# With robust losses the iterates must still be Ceres' (Triggs' correction as Ceres applies it).
foreach(loss huber cauchy)
  add_test(NAME cli.bench_solver.bal_subset_${loss}
           COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_bench_solver.py $<TARGET_FILE:sulvio>
                   ${PROJECT_SOURCE_DIR}/data/bal/bal-ladybug-problem-49-7776-pre-shrink-1800.txt --loss ${loss} --loss-scale 2)
endforeach()

# A VIO window through both solvers: the IMU, reprojection and prior factors and the SE3 manifold
# must give Ceres the same iterates.
add_test(NAME cli.bench_window.same_as_ceres
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_bench_window.py $<TARGET_FILE:sulvio>
                 ${PROJECT_SOURCE_DIR}/data/euroc/calibration/mav0)

# The simulator on the bundled trajectory and calibration: a complete ASL folder that the EuRoC
# reader opens (31 stereo pairs: 1.5 s at 20 Hz, both ends), no silent overwrite, missing calibration named.
set(SIM_OUT ${CMAKE_CURRENT_BINARY_DIR}/sim_cli)
add_test(NAME cli.simulate.short
         COMMAND sulvio simulate --trajectory ${V101}/groundtruth_official.txt --calib ${PROJECT_SOURCE_DIR}/data/euroc/calibration
                 --out ${SIM_OUT} --start 5 --seconds 1.5 --seed 3 --preset medium --overwrite --json ${SIM_OUT}.json)
set_tests_properties(cli.simulate.short PROPERTIES FIXTURES_SETUP sim_cli
                     PASS_REGULAR_EXPRESSION "EuRoC reader: 31 pairs, 0 warnings")
add_test(NAME cli.simulate.no_overwrite
         COMMAND sulvio simulate --trajectory ${V101}/groundtruth_official.txt --calib ${PROJECT_SOURCE_DIR}/data/euroc/calibration
                 --out ${SIM_OUT} --seconds 1.5)
set_tests_properties(cli.simulate.no_overwrite PROPERTIES FIXTURES_REQUIRED sim_cli
                     PASS_REGULAR_EXPRESSION "sim_cli/mav0: already exists; pass --overwrite")
add_test(NAME cli.simulate.missing_calibration
         COMMAND sulvio simulate --trajectory ${V101}/groundtruth_official.txt --calib ${CMAKE_CURRENT_BINARY_DIR}/no_calibration
                 --out ${CMAKE_CURRENT_BINARY_DIR}/sim_none --seconds 1.5)
set_tests_properties(cli.simulate.missing_calibration PROPERTIES PASS_REGULAR_EXPRESSION "no_calibration/cam0/sensor.yaml: calibration not found")
# --if-missing keeps a folder of the current format and refuses one an older simulator rendered.
add_test(NAME cli.simulate.if_missing_stale
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_simulate_stale.py $<TARGET_FILE:sulvio> ${SIM_OUT}
                 ${V101}/groundtruth_official.txt ${PROJECT_SOURCE_DIR}/data/euroc/calibration ${CMAKE_CURRENT_BINARY_DIR}/sim_stale)
set_tests_properties(cli.simulate.if_missing_stale PROPERTIES FIXTURES_REQUIRED sim_cli)

# The frontend alone over the simulated folder, scored against the truth from mav0/sim/.
add_test(NAME cli.track.simulated
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_track_json.py $<TARGET_FILE:sulvio> ${SIM_OUT})
set_tests_properties(cli.track.simulated PROPERTIES FIXTURES_REQUIRED sim_cli)
# On real frames: statistics, no truth section.
add_test(NAME cli.track.real COMMAND sulvio track ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_micro --debug-images ${CMAKE_CURRENT_BINARY_DIR}/track_debug)
set_tests_properties(cli.track.real PROPERTIES PASS_REGULAR_EXPRESSION "3 stereo frames \\(0 unreadable\\)")

# The IMU factor's consistency check on the bundled real V1_02 IMU and ground truth, and its errors.
add_test(NAME cli.imu_check.real_v1_02
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_imu_check.py $<TARGET_FILE:sulvio> ${PROJECT_SOURCE_DIR}/data)

# sulvio run: a 6 s simulated sequence (a moving start), twice deterministically (same bytes), the
# summary's keys and evaluation, Ctrl-C; the real V1_01 frames; a bad config named by file and line.
set(RUN_SIM ${CMAKE_CURRENT_BINARY_DIR}/run_cli)
add_test(NAME cli.run.simulate
         COMMAND sulvio simulate --trajectory ${V101}/groundtruth_official.txt --calib ${PROJECT_SOURCE_DIR}/data/euroc/calibration
                 --out ${RUN_SIM} --start 40 --seconds 6 --seed 4 --preset medium --overwrite)
set_tests_properties(cli.run.simulate PROPERTIES FIXTURES_SETUP run_cli)
add_test(NAME cli.run.simulated
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_run.py $<TARGET_FILE:sulvio> ${RUN_SIM})
set_tests_properties(cli.run.simulated PROPERTIES FIXTURES_REQUIRED run_cli)
add_test(NAME cli.run.learners
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_run_learners.py $<TARGET_FILE:sulvio> ${RUN_SIM}
                 ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz)
set_tests_properties(cli.run.learners PROPERTIES FIXTURES_REQUIRED run_cli)
# Windows recorded by a run, solved again by sulvio and Ceres' two Schur solvers: the same iterates.
add_test(NAME cli.run.record_windows
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_record_windows.py $<TARGET_FILE:sulvio> ${RUN_SIM})
set_tests_properties(cli.run.record_windows PROPERTIES FIXTURES_REQUIRED run_cli)
add_test(NAME cli.run.real
         COMMAND sulvio run ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz --deterministic --out ${CMAKE_CURRENT_BINARY_DIR}/run_real)
set_tests_properties(cli.run.real PROPERTIES PASS_REGULAR_EXPRESSION "initialized: static start")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/bad_config.yaml "mapping:\n  window_keyframes: 10\n  huber: 2\n")
add_test(NAME cli.run.bad_config
         COMMAND sulvio run ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz --config ${CMAKE_CURRENT_BINARY_DIR}/bad_config.yaml
                 --out ${CMAKE_CURRENT_BINARY_DIR}/run_bad)
set_tests_properties(cli.run.bad_config PROPERTIES PASS_REGULAR_EXPRESSION "bad_config.yaml:3: unknown key 'mapping.huber'")
add_test(NAME cli.run.unknown_learner
         COMMAND sulvio run ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz --learner nosuch --out ${CMAKE_CURRENT_BINARY_DIR}/run_bad)
set_tests_properties(cli.run.unknown_learner PROPERTIES PASS_REGULAR_EXPRESSION "unknown learner 'nosuch' \\(registered: uniform")

# sulvio batch (local pool, resume, a failing job), the same sweep as job lines through GNU parallel,
# and sulvio report over both (Table 1, csv, json, plots).
add_test(NAME cli.batch_parallel_report
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_batch.py $<TARGET_FILE:sulvio> ${V101}/groundtruth_official.txt
                 ${PROJECT_SOURCE_DIR}/data/euroc/calibration)
set_tests_properties(cli.batch_parallel_report PROPERTIES TIMEOUT 900)

# A run killed with SIGKILL at random moments keeps complete, finite files up to its last frame; SIGINT
# ends it with everything written and the summary marked interrupted.
add_test(NAME cli.run_killed_keeps_files
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_run_kill.py $<TARGET_FILE:sulvio> ${V101}/groundtruth_official.txt
                 ${PROJECT_SOURCE_DIR}/data/euroc/calibration)
set_tests_properties(cli.run_killed_keeps_files PROPERTIES TIMEOUT 600)

# Fault scenarios on an 18 s simulated sequence (scripts/faults runs all of them on 30 s): unsorted
# stamps, a corrupt image, a 500 ms IMU gap, 2 s of black frames, a wrong cam1 extrinsic; each run
# must survive (exit 0, a summary, a finite trajectory), say what happened, and keep its ATE under
# 20 mm (measured 1.8-4.5 mm; placing black_2s's new segment at the last good pose instead of
# carrying it by the IMU gave 495 mm on 30 s).
add_test(NAME cli.faults_subset
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${PROJECT_SOURCE_DIR}/tools/faults/faults.py $<TARGET_FILE:sulvio> --gt ${V101}/groundtruth_official.txt
                 --calib ${PROJECT_SOURCE_DIR}/data/euroc/calibration --out ${CMAKE_CURRENT_BINARY_DIR}/faults --seconds 18
                 --only duplicate_stamps out_of_order truncated_png imu_gap_500ms black_2s cam1_extrinsic_2deg --ate-bound-mm 20)
set_tests_properties(cli.faults_subset PROPERTIES TIMEOUT 900)

# The simulator's euroc preset against the bundled real V1_01 frames (tools/realism/realism.py on a
# 1.5 s span, the mean of 4 rooms): image means, saturation, gradient histogram, KLT residual, stereo
# losses behind the vehicle's body, reference-alignment losses, strong corners, exposure steps,
# brightness jitter and the stereo depth within bounds that each fail with its cause switched off (`sulvio simulate --without
# room|auto-exposure|lights|plain-surfaces|noise|vehicle-body|pixel-area|markings|exposure-steps|brightness-jitter|body-flicker`).
add_test(NAME cli.realism_euroc
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_realism.py $<TARGET_FILE:sulvio> ${V101}/groundtruth_official.txt
                 ${PROJECT_SOURCE_DIR}/data/euroc/calibration ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz ${CMAKE_CURRENT_BINARY_DIR}/realism)
set_tests_properties(cli.realism_euroc PROPERTIES TIMEOUT 300)

# tools/realism/gain_probe.py: tracks lost at a pure exposure step on the bundled real frames (tens at
# the real cam0 step of -1.9%, more at -10%), its input untouched, a missing folder or a pair beyond
# the end an error.
add_test(NAME cli.gain_probe
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_gain_probe.py $<TARGET_FILE:sulvio> ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz)
set_tests_properties(cli.gain_probe PROPERTIES TIMEOUT 300)

# tools/realism/stereo_failures.py and `sulvio track --stereo-failures`: the epipolar failures of the
# bundled real frames listed as counted, in classes that add up, the real causes present; bad input an
# error naming it.
add_test(NAME cli.stereo_failures
         COMMAND ${SULVIO_SYSTEM_PYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/check_stereo_failures.py $<TARGET_FILE:sulvio> ${PROJECT_SOURCE_DIR}/data/euroc/V1_01_real_5hz)
set_tests_properties(cli.stereo_failures PROPERTIES TIMEOUT 300)
