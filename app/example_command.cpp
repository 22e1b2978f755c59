// hyperskin example: the built-in synthetic animation, as OBJ files.
#include <hyperskin/io/obj.h>
#include <hyperskin/io/staging.h>

#include <cstdio>
#include <filesystem>

#include "command_util.h"
#include "commands.h"

namespace hyperskin::app {

int run_example(const ExampleArgs& args, const CommonArgs& common) {
  return run_guarded([&] {
    set_threads(common.threads);
    io::StagedDirectory out(args.out, args.force, {}, "");
    const SyntheticAnimation s = make_synthetic_animation(args.synthetic);
    const Animation& a = s.animation;
    io::write_obj(out.file("rest.obj"), a.rest, a.faces);
    std::filesystem::create_directory(out.file("poses"));
    for (int p = 0; p < a.num_poses(); ++p)
      io::write_obj(out.file("poses/" + a.pose_names[p] + ".obj"), a.pose(p), a.faces);
    out.commit();
    if (common.verbosity != Verbosity::quiet)
      std::fprintf(stderr, "wrote a synthetic tube: %d vertices, %d poses, made by %d bones, to %s/{rest.obj,poses/}\n",
                   a.num_vertices(), a.num_poses(), args.synthetic.handles, args.out.c_str());
    return static_cast<int>(kOk);
  });
}

}  // namespace hyperskin::app
