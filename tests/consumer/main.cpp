// Fits a rig for a game engine to an animation, writes it as `hyperskin fit` does, and reads it back.
//   consumer OUT_DIR [REST.obj POSES_DIR]
#include <hyperskin/fit.h>
#include <hyperskin/io/obj.h>
#include <hyperskin/io/rig.h>
#include <hyperskin/synthetic.h>
#include <hyperskin/version.h>

#include <cstdio>

int main(int argc, char** argv) {
  if (argc != 2 && argc != 4) {
    std::fprintf(stderr, "usage: consumer OUT_DIR [REST.obj POSES_DIR]\n");
    return 2;
  }
  try {
    // The animation: OBJ files, or else the built-in synthetic tube bent by 4 bones.
    hyperskin::Animation animation;
    if (argc == 4) {
      animation = hyperskin::io::read_obj_animation(argv[2], {argv[3]});
    } else {
      hyperskin::SyntheticOptions tube;
      tube.handles = 4;
      animation = hyperskin::make_synthetic_animation(tube).animation;
    }
    hyperskin::FitOptions options;  // the defaults of `hyperskin fit --help`
    options.handles = 4;            // -H 4
    options.refine.rigid = true;    // --rigid
    options.refine.max_influences = 4;  // -K 4
    const hyperskin::FitResult result = hyperskin::fit(animation, options);
    std::printf("hyperskin %s: E_RMS %.4g with %d handles\n", HYPERSKIN_VERSION, result.metrics.e_rms,
                result.rig.num_handles());

    hyperskin::io::write_rig(argv[1], result.rig);  // weights.npy, transforms.npy, skin.txt
    const hyperskin::Rig back = hyperskin::io::read_rig(argv[1]);
    const hyperskin::Metrics m = hyperskin::compare_to_rig(animation.rest, animation.poses, back);
    std::printf("read back: E_RMS %.4g\n", m.e_rms);
    return m.e_rms == result.metrics.e_rms ? 0 : 1;
  } catch (const hyperskin::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
