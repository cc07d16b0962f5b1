// The PDF report. All text comes from data.json (written by reports.pdf from reports.content), so the PDF
// prints the same strings as the HTML; this file only lays them out.
#let doc = json("data.json")
#set document(title: doc.title, date: none)
#set page(paper: "a4", margin: (x: 16mm, top: 18mm, bottom: 20mm),
          numbering: "1 / 1", number-align: center)
#set text(size: 9.5pt, lang: "en", font: ("Libertinus Serif", "New Computer Modern", "DejaVu Sans Mono"))
#set par(justify: false)
#set heading(numbering: "1.")
#show heading.where(level: 1): it => block(above: 1.4em, below: 0.7em, text(size: 12pt, it))
#show figure.where(kind: table): set figure.caption(position: top)
#show figure: set block(breakable: true)
#show figure.caption: set text(size: 9pt)
#set table(inset: (x: 3.5pt, y: 3.5pt), stroke: (x, y) => if y == 0 { (bottom: 0.8pt) } else { (bottom: 0.3pt + luma(190)) })

#let palette = (
  ok: (fg: rgb("#0b6e3b"), bg: rgb("#e3f4ea"), mark: "✓ "),
  bad: (fg: rgb("#a1260d"), bg: rgb("#fbe6df"), mark: "✗ "),
  undecided: (fg: rgb("#5b4a00"), bg: rgb("#f6efcc"), mark: "? "),
)
#let vstatus = (certified: "ok", not_certified: "bad", undecided: "undecided")

#let cell(c) = {
  if type(c) == dictionary and "m" in c {
    let m = $#math.mat(delim: "[", ..c.at("m").map(r => r.map(v => [#v])))$
    if c.at("sup", default: none) != none { $#m^#c.at("sup")$ } else { m }
  } else if type(c) == dictionary and "s" in c {
    let p = palette.at(c.at("c"))
    box(fill: p.bg, inset: (x: 2pt, y: 1.5pt), radius: 2pt, text(fill: p.fg, weight: "bold", p.mark + c.at("s")))
  } else { c }
}

#let tbl(b) = {
  let n = b.header.len()
  figure(kind: table, caption: b.caption, {
    set text(size: if n > 8 { 6.6pt } else if n > 5 { 7.6pt } else { 8.5pt })
    let cols = if b.widths == none { n } else { b.widths.map(w => w * 1fr) }
    table(columns: cols, align: left + top,
      table.header(..b.header.map(h => strong(h))),
      ..b.rows.flatten().map(cell))
    if b.note != "" { align(left, text(size: 7.5pt, fill: luma(80), b.note)) }
  })
}

#align(center, text(size: 15pt, weight: "bold", doc.title))
#align(center, text(size: 8.5pt, fill: luma(80), doc.subtitle))
#v(4pt)

#for s in doc.sections {
  heading(level: 1, s.title)
  for b in s.blocks {
    if b.kind == "verdict" {
      let p = palette.at(vstatus.at(b.status))
      block(width: 100%, stroke: 2pt + p.fg, fill: p.bg, inset: 9pt, radius: 4pt, {
        text(size: 16pt, weight: "bold", fill: p.fg, b.label)
        parbreak()
        b.reason
        parbreak()
        grid(columns: (auto, 1fr), column-gutter: 8pt, row-gutter: 4pt,
          strong("Uncertainty"), b.uncertainty, strong("Formulations"), b.formulation,
          ..if b.at("known", default: none) != none { (strong("What is known"), b.known) } else { () })
      })
      tbl(b.table)
    } else if b.kind == "p" {
      par(b.text)
    } else if b.kind == "table" {
      tbl(b)
    } else if b.kind == "figure" {
      figure(image("fig/" + b.name + ".svg", width: if b.name in ("frontier", "margin") { 62% } else { 100% }),
             caption: b.caption)
    } else if b.kind == "code" {
      [Reproduce this report:]
      block(fill: luma(244), inset: 6pt, width: 100%, raw(b.text, block: true))
    }
  }
}
