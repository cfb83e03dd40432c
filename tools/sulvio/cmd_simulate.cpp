// sulvio simulate: render an EuRoC-format stereo-inertial sequence from a real trajectory and
// calibration (tools/sim/simulation.hpp), print progress and the time per stage.
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>

#include "common/json_io.hpp"
#include "sim/simulation.hpp"
#include "sulvio/commands.hpp"
#include "sulvio/core/euroc.hpp"
#include "sulvio/core/trajectory_io.hpp"

namespace sulvio::tools {

Action register_simulate(CLI::App& app) {
  struct Opts {
    std::string trajectory, calib, out, preset = "easy", json;
    std::vector<std::string> without;
    double start = 0.0, seconds = 0.0;
    std::uint64_t seed = 1;
    bool overwrite = false, if_missing = false;
  };
  auto o = std::make_shared<Opts>();
  app.add_option("--trajectory", o->trajectory, "Body (IMU) trajectory: TUM .txt (seconds) or EuRoC .csv (ns)")->required();
  app.add_option("--calib", o->calib, "Calibration folder with cam0/, cam1/, imu0/ sensor.yaml (or its parent holding mav0/)")->required();
  app.add_option("--out", o->out, "Output folder; the sequence goes to OUT/mav0")->required();
  app.add_option("--start", o->start, "Start, seconds after the trajectory's first pose")->check(CLI::NonNegativeNumber);
  app.add_option("--seconds", o->seconds, "Length in seconds (0: to the end)")->check(CLI::NonNegativeNumber);
  app.add_option("--seed", o->seed, "Seed of the scene, textures and noise (same seed, same bytes)");
  app.add_option("--preset", o->preset, "Noise and photometric preset")->check(CLI::IsMember({"easy", "medium", "hard", "euroc"}));
  app.add_option("--without", o->without,
                 "Switch causes of the preset off (ablation): room (the room around the simulated window only, walls 1.5-4 m beyond it, at least "
                 "12 m wide), lights, plain-surfaces, markings, auto-exposure, exposure-steps (continuous exposure, "
                 "corrected by 30% every frame), brightness-jitter (the light's, the cameras' and the body's), body-flicker (the vehicle body's alone), calibration-error, imu-errors, noise, vignetting, vignetting-centre (both cameras' "
                 "vignetting centred on their principal points), blur, psf, vehicle-body, pixel-area (one ray per pixel, isotropic texture footprint)")
      ->check(CLI::IsMember({"room", "lights", "plain-surfaces", "markings", "auto-exposure", "exposure-steps", "brightness-jitter", "body-flicker", "calibration-error", "imu-errors", "noise", "vignetting", "vignetting-centre", "blur", "psf", "vehicle-body", "pixel-area"}));
  app.add_flag("--overwrite", o->overwrite, "Replace an existing OUT/mav0");
  app.add_flag("--if-missing", o->if_missing,
               "Keep an existing OUT (exit 0); else render into a temporary folder renamed to OUT when complete, so that concurrent or "
               "killed runs never leave a half-written OUT (what `sulvio batch` uses)")
      ->excludes("--overwrite");
  app.add_option("--json", o->json, "Write the statistics as JSON");
  return [o] {
    std::filesystem::path final_out = std::filesystem::absolute(o->out).lexically_normal();
    if (final_out.filename().empty()) final_out = final_out.parent_path();  // "OUT/" is OUT
    if (o->if_missing) {
      if (std::filesystem::exists(final_out / "mav0")) {
        // A record of an older format was rendered by an older simulator: its images are not what
        // this one renders (version 2: before the pixel area and the isotropic grain; 3: before the
        // exposure steps; 4: before the markings, the layout and the finer grain; 5: the edge step of 0.15; 6: before the
        // room around the whole trajectory, the floor tape and the weaker mottling; 7: before the vignetting centres; 8: cam1's centre at 30 px right, 7 px up; 9: before the vehicle body's flicker).
        const int v = sim::Simulation::record_format_version(final_out);
        if (v != 0 && v != sim::Simulation::current_format_version(false) && v != sim::Simulation::current_format_version(true))
          throw IoError(final_out / "mav0" / "sim" / "scene.yaml", "format_version " + std::to_string(v) +
                                                                       " was rendered by an older simulator; delete the folder, or pass --overwrite instead of --if-missing");
        std::printf("%s/mav0 exists: kept (--if-missing)\n", o->out.c_str());
        return 0;
      }
      if (!final_out.parent_path().empty()) std::filesystem::create_directories(final_out.parent_path());
      // Unique across processes and hosts sharing the folder (a partial of a killed render stays for
      // inspection; it never counts as the sequence).
      char host[64] = "host";
      ::gethostname(host, sizeof host - 1);
      o->out = final_out.string() + ".partial." + host + "." + std::to_string(::getpid());
      std::filesystem::remove_all(o->out);
    }
    std::vector<std::size_t> lines;
    const Trajectory traj = read_trajectory(o->trajectory, &lines);
    sim::SimulationOptions so;
    so.start_s = o->start;
    so.seconds = o->seconds;
    so.seed = o->seed;
    so.preset = sim::preset(o->preset);
    for (const std::string& w : o->without) {
      sim::Preset& p = so.preset;
      if (w == "room") {  // the default layout's room, around the window's path
        const sim::SceneGenerationOptions d;
        p.room_encloses_trajectory = false;
        p.layout.margin_min_m = d.margin_min_m, p.layout.margin_max_m = d.margin_max_m, p.layout.min_extent_m = d.min_extent_m;
      }
      if (w == "lights") p.materials.light_share = 0.0;
      if (w == "plain-surfaces") p.materials.plain_share = 0.0;
      if (w == "markings") p.materials.marking_share = 0.0;
      if (w == "auto-exposure") p.auto_exposure.enabled = false;
      if (w == "exposure-steps") {  // the continuous controller of the other presets: every frame, its default rate
        const sim::AutoExposureOptions continuous;
        p.auto_exposure.update_frames = continuous.update_frames, p.auto_exposure.step_rel = continuous.step_rel, p.auto_exposure.rate = continuous.rate;
      }
      if (w == "brightness-jitter") p.jitter = sim::BrightnessJitter{};
      if (w == "body-flicker") p.jitter.body_rel[0] = p.jitter.body_rel[1] = 0.0;
      if (w == "calibration-error") p.calibration_error = {};
      if (w == "imu-errors") p.imu_errors = {};
      if (w == "noise") p.photometric.read_noise_dn = p.photometric.shot_noise_dn = 0.0;
      if (w == "vignetting") p.photometric.vignetting = 0.0;
      if (w == "vignetting-centre") for (auto& c : p.vignetting_centre_px) c[0] = c[1] = 0.0;
      if (w == "blur") p.exposure_s = 0.0;
      if (w == "psf") p.photometric.psf_sigma_px = 0.0;
      if (w == "vehicle-body") p.vehicle_body = {}, p.jitter.body_rel[0] = p.jitter.body_rel[1] = 0.0;  // no body, no flicker
      if (w == "pixel-area") p.photometric.edge_samples = 0, p.photometric.anisotropic_samples = 1;
      spdlog::info("preset {} without {}", p.name, w);
      p.name += "-without-" + w;  // recorded: runs on ablated sequences say so
    }
    const sim::Simulation s = sim::Simulation::create(traj, o->trajectory, lines, o->calib, so);
    const auto& d = s.scene().description();
    spdlog::info("simulating {:.2f} s ({} stereo frames, {} IMU samples), preset {}, seed {}", 1e-9 * static_cast<double>(s.end_ns() - s.start_ns()),
                 s.frame_times().size(), s.imu_times().size(), s.preset().name, s.seed());
    spdlog::info("scene: room {:.1f} x {:.1f} x {:.1f} m, {} boxes and pillars", d.room.hi.x() - d.room.lo.x(), d.room.hi.y() - d.room.lo.y(),
                 d.room.hi.z() - d.room.lo.z(), d.boxes.size());
    std::size_t last = 0;
    const sim::WriteStats st = s.write(o->out, o->overwrite, [&](std::size_t done, std::size_t total) {
      if (done == total || done >= last + std::max<std::size_t>(1, total / 10)) {
        spdlog::info("  {:5.1f}%  {}/{} stereo frames", 100.0 * static_cast<double>(done) / static_cast<double>(total), done, total);
        last = done;
      }
    });
    // Round trip: the project's own EuRoC reader must open what was written.
    const EurocDataset ds = EurocDataset::open(o->out, EurocOptions{.require_groundtruth = true});
    if (o->if_missing) {
      // Complete: into place. rename() replaces an empty OUT; if another process has put a complete
      // one there meanwhile, that one stays (the same seed gives the same bytes) and ours goes.
      std::error_code ec;
      std::filesystem::rename(o->out, final_out, ec);
      if (ec) {
        if (!std::filesystem::exists(final_out / "mav0")) throw IoError(final_out, "cannot move the rendered sequence into place: " + ec.message());
        spdlog::info("{} was rendered meanwhile by another process: kept, this copy removed", final_out.string());
        std::filesystem::remove_all(o->out);
      }
      o->out = final_out.string();
    }
    const double n = static_cast<double>(st.frames);
    std::printf("wrote %s/mav0: %zu stereo frames, %zu IMU samples, %zu ground-truth rows (EuRoC reader: %zu pairs, %zu warnings)\n",
                o->out.c_str(), st.frames, st.imu_samples, ds.groundtruth().size(), ds.stereo_frames().size(), ds.warnings().size());
    std::printf("%.1f stereo frames/s (%.2f s wall, 2 threads)\n", n / st.seconds_total, st.seconds_total);
    std::printf("per stereo frame, CPU ms summed over both cameras:\n");
    std::printf("  ray casting + texture  %7.2f\n  motion blur            %7.2f\n  photometric + noise    %7.2f\n  PNG encoding           %7.2f\n"
                "  file output            %7.2f\n",
                st.render.raycast_ms / n, st.render.blur_ms / n, st.render.photometric_ms / n, st.encode_ms / n, st.write_ms / n);
    std::printf("  IMU, ground truth and csv files (once): %.1f ms\n", st.imu_ms);
    std::vector<float> depth = st.depth_samples_m;
    std::sort(depth.begin(), depth.end());
    auto q = [&](double f) { return depth.empty() ? 0.0 : static_cast<double>(depth[static_cast<std::size_t>(f * static_cast<double>(depth.size() - 1))]); };
    std::printf("scene range along cam0 rays (m): min %.2f, 5%% %.2f, median %.2f, 95%% %.2f, max %.2f\n", q(0.0), q(0.05), q(0.5), q(0.95), q(1.0));
    if (!o->json.empty()) {
      nlohmann::ordered_json j;
      j["frames"] = st.frames;
      j["imu_samples"] = st.imu_samples;
      j["stereo_fps"] = n / st.seconds_total;
      j["seconds_wall"] = st.seconds_total;
      j["ms_raycast"] = st.render.raycast_ms / n;
      j["ms_blur"] = st.render.blur_ms / n;
      j["ms_photometric"] = st.render.photometric_ms / n;
      j["ms_encode"] = st.encode_ms / n;
      j["ms_write"] = st.write_ms / n;
      j["range_min_m"] = q(0.0);
      j["range_median_m"] = q(0.5);
      j["range_max_m"] = q(1.0);
      write_json_file(o->json, j);
    }
    return 0;
  };
}

}  // namespace sulvio::tools
