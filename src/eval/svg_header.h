#pragma once
// The opening of every SVG picture that eval and report draw: the XML declaration, the <svg>
// element and a white background. The caller appends the content and "</svg>\n".

#include <fmt/format.h>

#include <iterator>

namespace dgmap::eval {

// A chart drawn in pixel coordinates: width × height pixels, 12 px sans-serif text.
inline void OpenChartSvg(fmt::memory_buffer& svg, double width, double height) {
  fmt::format_to(std::back_inserter(svg),
                 "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                 "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{0}\" height=\"{1}\" "
                 "viewBox=\"0 0 {0} {1}\" font-family=\"sans-serif\" font-size=\"12\">\n"
                 "<rect width=\"{0}\" height=\"{1}\" fill=\"white\"/>\n",
                 width, height);
}

// A picture drawn in its own units: the view box of width × height from (view_x, view_y), shown
// at width × height pixels, with text of font_size. Declares xlink for embedded images (older
// viewers read only xlink:href).
inline void OpenPictureSvg(fmt::memory_buffer& svg, double width, double height, double view_x,
                           double view_y, double font_size) {
  fmt::format_to(std::back_inserter(svg),
                 "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
                 "<svg xmlns=\"http://www.w3.org/2000/svg\" "
                 "xmlns:xlink=\"http://www.w3.org/1999/xlink\" width=\"{0:.0f}\" "
                 "height=\"{1:.0f}\" viewBox=\"{2:.2f} {3:.2f} {0:.2f} {1:.2f}\" "
                 "font-family=\"sans-serif\" font-size=\"{4:.1f}\">\n"
                 "<rect x=\"{2:.2f}\" y=\"{3:.2f}\" width=\"{0:.2f}\" height=\"{1:.2f}\" "
                 "fill=\"white\"/>\n",
                 width, height, view_x, view_y, font_size);
}

}  // namespace dgmap::eval
