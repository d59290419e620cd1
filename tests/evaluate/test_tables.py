"""The tables of udf_lib.evaluate.tables: what a row and a column say."""
from udf_lib.evaluate import format_table1, format_table2, format_table5, rows_from_results


def test_a_row_without_the_tables_numbers_is_left_out_and_the_all_columns_are_named():
    """The rigid rows (flow only) used to stand in Tables 2 and 5 as rows of '--'; Table 1
    had two columns headed "All"."""
    rows = rows_from_results({"flow.epe_all": 3.0, "disp.d1_all": 0.1, "depth.abs_rel": 0.2,
                              "mask.mean_iou": 0.5, "rigid_ego.flow.epe_all": 4.0,
                              "rigid_align.flow.epe_all": 3.5}, "mine")
    t1, t2, t5 = format_table1(rows), format_table2(rows), format_table5(rows)
    assert "| Method | Noc | Occ | All (2012) | Move | Static | All (2015) | Fl-all |" in t1
    assert "| mine (Ego-motion) |" in t1 and "| mine (Ego+align) |" in t1
    for table in (t2, t5):
        assert "| mine |" in table
        assert "| mine (Ego-motion) |" not in table and "| mine (Ego+align) |" not in table
