// Confidence ellipses from a 2x2 covariance, the same construction as service.ident.poles.ellipse:
// boundary of {x : (x - m)^T C^-1 (x - m) <= sigma^2}; in 2-D it holds 1 - exp(-sigma^2 / 2) of
// a Gaussian's mass (98.89 % at sigma = 3). Never drawn at a fixed size.

// Eigen-decomposition of the symmetric [[a, b], [b, c]]: eigenvalues l1 >= l2 and the angle of
// the first eigenvector.
export function eig2(a, b, c) {
  const mid = (a + c) / 2;
  const rad = Math.hypot((a - c) / 2, b);
  return { l1: mid + rad, l2: mid - rad, theta: 0.5 * Math.atan2(2 * b, a - c) };
}

// n points (closed) on the sigma-ellipse of mean [mx, my] and covariance cov [[a, b], [b, c]].
// Returns {x: [...], y: [...]} or null when the covariance is not finite.
export function ellipsePoints(mean, cov, sigma = 3, n = 49) {
  const a = cov[0][0], b = 0.5 * (cov[0][1] + cov[1][0]), c = cov[1][1];
  if (![a, b, c, mean[0], mean[1]].every(Number.isFinite)) return null;
  const { l1, l2, theta } = eig2(a, b, c);
  const r1 = sigma * Math.sqrt(Math.max(l1, 0)), r2 = sigma * Math.sqrt(Math.max(l2, 0));
  const ct = Math.cos(theta), st = Math.sin(theta);
  const x = new Array(n), y = new Array(n);
  for (let i = 0; i < n; i++) {
    const t = (2 * Math.PI * i) / (n - 1);
    const u = r1 * Math.cos(t), v = r2 * Math.sin(t);
    x[i] = mean[0] + u * ct - v * st;
    y[i] = mean[1] + u * st + v * ct;
  }
  return { x, y };
}

// Many ellipses as one Plotly trace: segments separated by null (one trace per group keeps
// thousands of poles fast).
export function ellipseTrace(items, meanOf, covOf, sigma) {
  const x = [], y = [];
  for (const it of items) {
    const e = ellipsePoints(meanOf(it), covOf(it), sigma);
    if (!e) continue;
    x.push(...e.x, null);
    y.push(...e.y, null);
  }
  return { x, y };
}

// Ellipse given by centre, semi-axes and rotation (alarm rule regions).
export function axesEllipse(center, axes, angle, n = 73) {
  const x = [], y = [];
  const ct = Math.cos(angle || 0), st = Math.sin(angle || 0);
  for (let i = 0; i < n; i++) {
    const t = (2 * Math.PI * i) / (n - 1);
    const u = axes[0] * Math.cos(t), v = axes[1] * Math.sin(t);
    x.push(center[0] + u * ct - v * st);
    y.push(center[1] + u * st + v * ct);
  }
  return { x, y };
}
