// Build the dashboard into service/api/dashboard/static/ (committed, so the API serves it with no
// npm, CDN or internet): bundle src/main.js with Plotly (cartesian build) into one minified file,
// copy index.html and app.css. Run: npm ci && npm run build
import { build } from "esbuild";
import { copyFileSync, mkdirSync, readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const out = join(here, "..", "service", "api", "dashboard", "static");
mkdirSync(out, { recursive: true });
const pkg = JSON.parse(readFileSync(join(here, "package.json"), "utf8"));

await build({
  entryPoints: [join(here, "src", "main.js")],
  bundle: true,
  minify: true,
  format: "iife",
  target: ["es2020"],
  outfile: join(out, "dashboard.js"),
  legalComments: "eof",
  banner: { js: `/* PoleWatch dashboard ${pkg.version}; bundles plotly.js-cartesian-dist-min ${pkg.dependencies["plotly.js-cartesian-dist-min"]} (MIT). Built by frontend/build.mjs: do not edit. */` },
  logLevel: "info",
});
for (const f of ["index.html", "app.css"]) copyFileSync(join(here, "src", f), join(out, f));
