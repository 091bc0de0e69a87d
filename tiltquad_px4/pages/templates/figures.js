/* Draws the figure specifications of a tiltquad-px4 page with BokehJS (inlined above).
   Each element whose data-figure attribute names a figure of the JSON in #tiltquad-figures gets it. */
(function () {
  "use strict";
  var TOOLS = "xpan,xwheel_zoom,box_zoom,reset,save";
  var shared = {};

  function decode(b64) {
    var s = atob(b64), bytes = new Uint8Array(s.length);
    for (var i = 0; i < s.length; i++) bytes[i] = s.charCodeAt(i);
    return new Float32Array(bytes.buffer);
  }

  function xRange(spec, panel) {
    if (spec.link) {
      if (!shared[spec.link]) {
        var r = spec.x_range;
        shared[spec.link] = new Bokeh.Range1d({start: r[0], end: r[1], bounds: [r[0], r[1]]});
      }
      return shared[spec.link];
    }
    var own = panel.x_range;
    return new Bokeh.Range1d({start: own[0], end: own[1], bounds: [own[0], own[1]]});
  }

  function plot(spec, xr, ylabel, xlabel, height) {
    var f = Bokeh.Plotting.figure({
      height: height, sizing_mode: "stretch_width", x_range: xr, tools: TOOLS,
      active_scroll: "xwheel_zoom", y_axis_type: spec.ylog ? "log" : "linear",
      x_axis_label: xlabel, y_axis_label: ylabel, min_border_left: 70});
    f.toolbar.logo = null;
    return f;
  }

  function styleLegend(f) {
    f.center.forEach(function (m) {
      if (m instanceof Bokeh.Legend) {
        m.setv({location: "top_left", click_policy: "hide", label_text_font_size: "8pt",
                padding: 2, spacing: 0, orientation: "horizontal", background_fill_alpha: 0.6});
      }
    });
  }

  function panelPlot(spec, panel, xlabel) {
    var f = plot(spec, xRange(spec, panel), panel.ylabel, xlabel, spec.height);
    panel.spans.forEach(function (s) {
      f.add_layout(new Bokeh.BoxAnnotation({left: s[0], right: s[1], fill_color: "#2ca02c",
                                            fill_alpha: 0.08, line_alpha: 0}));
    });
    var lines = panel.traces.map(function (t) {
      var src = new Bokeh.ColumnDataSource({data: {x: decode(t.x), y: decode(t.y)}});
      var attrs = {source: src, line_color: t.color, line_width: 1.2, legend_label: t.label,
                   name: t.label};
      return t.step ? f.step({field: "x"}, {field: "y"}, "after", attrs)
                    : f.line({field: "x"}, {field: "y"}, attrs);
    });
    if (lines.length) {
      f.add_tools(new Bokeh.HoverTool({renderers: lines, mode: "vline", tooltips: [
        ["", "$name"], [spec.xlabel, "@x{0.000}"], [panel.ylabel, "@y{0.[000]}"]]}));
      styleLegend(f);
    }
    return f;
  }

  function stripPlot(spec, strip) {
    var f = plot(spec, xRange(spec, {x_range: spec.x_range}), null, null, 110);
    f.y_range = new Bokeh.Range1d({start: 0, end: 3});
    f.left.forEach(function (axis) { axis.visible = false; });
    var rows = [[strip.armed, 1, "#d62728", "armed"], [strip.in_air, 0, "#1f77b4", "in air"]];
    rows.forEach(function (r) {
      if (!r[0].length) return;
      f.quad({left: r[0].map(function (s) { return s[0]; }),
              right: r[0].map(function (s) { return s[1]; }),
              bottom: r[0].map(function () { return r[1] + 0.15; }),
              top: r[0].map(function () { return r[1] + 0.85; }),
              fill_color: r[2], fill_alpha: 0.6, line_alpha: 0, legend_label: r[3]});
    });
    if (strip.modes.length) {
      var src = new Bokeh.ColumnDataSource({data: {
        x: strip.modes.map(function (m) { return m[1]; }),
        y: strip.modes.map(function () { return 2.3; }),
        mode: strip.modes.map(function (m) { return m[0]; })}});
      var marks = f.scatter({field: "x"}, {field: "y"}, {source: src, marker: "triangle",
                                                         size: 7, color: "#444444",
                                                         legend_label: "mode change"});
      f.add_layout(new Bokeh.LabelSet({x: {field: "x"}, y: {field: "y"}, text: {field: "mode"},
                                       source: src, x_offset: 5, y_offset: -4,
                                       text_font_size: "7pt"}));
      f.add_tools(new Bokeh.HoverTool({renderers: [marks], tooltips: [
        ["mode", "@mode"], ["from [s]", "@x{0.000}"]]}));
    }
    styleLegend(f);
    return f;
  }

  function layout(spec) {
    var n = spec.panels.length;
    var last = spec.layout === "column";
    var plots = spec.panels.map(function (p, k) {
      return panelPlot(spec, p, !last || k === n - 1 ? spec.xlabel : null);
    });
    if (spec.layout === "column") {
      if (spec.strip) plots.unshift(stripPlot(spec, spec.strip));
      return new Bokeh.Column({children: plots, sizing_mode: "stretch_width"});
    }
    var per = spec.layout === "row" ? n : spec.ncols, rows = [];
    for (var i = 0; i < n; i += per) {
      rows.push(new Bokeh.Row({children: plots.slice(i, i + per), sizing_mode: "stretch_width"}));
    }
    return rows.length === 1 ? rows[0]
      : new Bokeh.Column({children: rows, sizing_mode: "stretch_width"});
  }

  function drawAll() {
    // one document for all figures, so the shared ranges link them
    var specs = JSON.parse(document.getElementById("tiltquad-figures").textContent);
    var doc = new Bokeh.Document(), targets = [];
    document.querySelectorAll("[data-figure]").forEach(function (div) {
      doc.add_root(layout(specs[div.getAttribute("data-figure")]));
      targets.push(div);
    });
    Bokeh.embed.add_document_standalone(doc, document.body, targets);
  }

  if (document.readyState === "loading") {
    document.addEventListener("DOMContentLoaded", drawAll);
  } else {
    drawAll();
  }
})();
