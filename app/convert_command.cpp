// hyperskin convert: any input as the OBJ folder that fit reads (rest.obj and poses/*.obj), to check the baking or
// to hand it to another tool.
#include <hyperskin/io/obj.h>
#include <hyperskin/io/staging.h>

#include <cstdio>
#include <filesystem>

#include "command_util.h"
#include "commands.h"

namespace hyperskin::app {

std::vector<std::string> input_files(const InputArgs& input) {
  std::vector<std::string> files = input.inputs;
  for (const std::string* f : {&input.source.rest, &input.source.faces})
    if (!f->empty()) files.push_back(*f);
  return files;
}

int run_convert(const ConvertArgs& args, const CommonArgs& common) {
  return run_guarded([&] {
    set_threads(common.threads);
    io::StagedDirectory out(args.out, args.force, input_files(args.input), "--out");
    std::vector<std::string> warnings;
    const Animation a = io::read_animation(args.input.inputs, args.input.source, &warnings);
    for (const std::string& w : warnings) std::fprintf(stderr, "hyperskin: warning: %s\n", w.c_str());
    try {
      io::write_obj(out.file("rest.obj"), a.rest, a.faces, a.texcoords, a.face_texcoords);
      std::filesystem::create_directory(out.file("poses"));
      for (int p = 0; p < a.num_poses(); ++p)
        io::write_obj(out.file("poses/" + a.pose_names[p] + ".obj"), a.pose(p), a.faces, a.texcoords,
                      a.face_texcoords);
    } catch (const Error& e) {
      throw Error(e.code(), out.as_target(e.what()));
    }
    out.commit();
    if (common.verbosity != Verbosity::quiet) {
      std::string meshes;
      for (size_t k = 0; k < a.mesh_names.size(); ++k) meshes += (k ? ", " : " (meshes: ") + a.mesh_names[k];
      if (!meshes.empty()) meshes += ")";
      char rate[48] = "";
      if (a.frames_per_second > 0) std::snprintf(rate, sizeof rate, " at %.4g fps", a.frames_per_second);
      std::fprintf(stderr, "hyperskin: wrote %s/{rest.obj, poses/}: %d vertices, %d faces, %d poses%s%s\n",
                   args.out.c_str(), a.num_vertices(), static_cast<int>(a.faces.rows()), a.num_poses(), rate,
                   meshes.c_str());
    }
    return static_cast<int>(kOk);
  });
}

}  // namespace hyperskin::app
