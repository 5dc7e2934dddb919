// PNG output of an Intersection frame (the raster of render.hpp written with stb_image_write).
// Reference: stb_image_write (Sean Barrett, public domain), Debian package libstb-dev.
// dial-requires: stb
#pragma once

#include <string>

#include "dial/core/error.hpp"
#include "dial/envs/intersection/render.hpp"

// Debian's libstb ships the compiled implementation (the dial_stb target defines DIAL_STB_LINKED); without it the
// implementation is compiled here with internal linkage, so several translation units may include this header.
#if !defined(DIAL_STB_LINKED)
#define STB_IMAGE_WRITE_STATIC
#define STB_IMAGE_WRITE_IMPLEMENTATION
#endif
#include <stb_image_write.h>

namespace dial::envs::intersection {

/// Writes an RGB image as PNG; throws IoError when the file cannot be written.
inline void write_png(const std::string& path, const Image& image) {
  require(image.width > 0 && image.height > 0, "write_png: empty image ", image.width, " x ", image.height);
  require_dimension("write_png image bytes", image.rgb.size(),
                    static_cast<std::size_t>(image.width) * static_cast<std::size_t>(image.height) * 3);
  if (stbi_write_png(path.c_str(), image.width, image.height, 3, image.rgb.data(), image.width * 3) == 0) {
    throw IoError(message("write_png: cannot write '", path, "'"));
  }
}

/// Renders the current scene of `env` and writes it to `path`.
inline void render_png(const std::string& path, const Intersection& env, const RenderOptions& options = {}) {
  write_png(path, render(env, options));
}

}  // namespace dial::envs::intersection
