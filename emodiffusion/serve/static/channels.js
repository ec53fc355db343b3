// The channel table: one row per ARKit channel, grouped by face region, with an "on" box (the
// channel drives the face), a "plot" box (its curve is drawn) and the values the faces show now.

export class ChannelTable {
  // names: canonical names in display order; upper: the upper-face names (the rest is "mouth").
  constructor(table, names, upper, { onToggle, onPlot }) {
    this.table = table;
    this.rows = new Map();
    const groups = [
      ["Upper face (brows, lids, eyes)", names.filter((n) => upper.has(n))],
      ["Mouth, jaw, cheeks, nose", names.filter((n) => !upper.has(n))],
    ];
    for (const [title, groupNames] of groups) {
      const body = document.createElement("tbody");
      body.innerHTML = `<tr class="group"><th colspan="5"></th></tr>`;
      body.querySelector("th").textContent = title;
      for (const name of groupNames) body.append(this._row(name, onToggle, onPlot));
      table.append(body);
    }
    this.headers = table.querySelectorAll("thead .value");
  }

  _row(name, onToggle, onPlot) {
    const row = document.createElement("tr");
    row.dataset.name = name;
    row.innerHTML = `<td><input type="checkbox" class="channel-on" title="show this channel" checked></td>
      <td><input type="checkbox" class="channel-plot" title="plot this channel"></td>
      <td class="name"><span class="swatch"></span><span class="label"></span></td>
      <td class="value value-a"></td><td class="value value-b"></td>`;
    row.querySelector(".label").textContent = name;
    for (const input of row.querySelectorAll("input")) input.dataset.name = name;
    row.querySelector(".channel-on").addEventListener("change", (event) => onToggle([name], event.target.checked));
    row.querySelector(".channel-plot").addEventListener("change", (event) => onPlot(name, event.target.checked));
    this.rows.set(name, {
      row,
      on: row.querySelector(".channel-on"),
      plot: row.querySelector(".channel-plot"),
      swatch: row.querySelector(".swatch"),
      values: row.querySelectorAll(".value"),
    });
    return row;
  }

  setOn(name, on) {
    const entry = this.rows.get(name);
    if (entry) entry.on.checked = on;
  }

  // present: names some loaded animation has; plotted: names drawn; colorOf: their plot colour.
  refresh(present, plotted, colorOf, headerLabels) {
    for (const [name, entry] of this.rows) {
      entry.row.classList.toggle("absent", !present.has(name));
      entry.plot.checked = plotted.includes(name);
      entry.swatch.style.background = colorOf(name) ?? "transparent";
    }
    headerLabels.forEach((label, i) => (this.headers[i].textContent = label));
  }

  // columns: for each pane, a function name -> value shown, or undefined (blank cell).
  showValues(columns) {
    for (const [name, entry] of this.rows) {
      columns.forEach((valueOf, i) => {
        const value = valueOf(name);
        entry.values[i].textContent = value === undefined ? "" : value.toFixed(2);
      });
    }
  }
}
