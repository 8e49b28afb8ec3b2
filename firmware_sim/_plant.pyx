# placeholder so the build works; the benchmark plant comes next
