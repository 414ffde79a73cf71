#pragma once

// The report page's assets, embedded at build time by client/web/embed.cmake (the generated
// report_assets.cc in the build tree).
namespace foresight::client::web {

// report.html with the markers WriteReport fills: /*@FORESIGHT_THREE@*/, /*@FORESIGHT_DATA@*/,
// /*@FORESIGHT_APP@*/.
extern const char kReportHtml[];
// The page script (report.js), a classic script using the global THREE.
extern const char kReportJs[];
// three.js's classic build (build/three.min.js of the pinned npm version), "" when absent.
extern const char kThreeJs[];
// Its version ("" when absent).
extern const char kThreeVersion[];

}  // namespace foresight::client::web
