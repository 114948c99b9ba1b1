# Warnings for the project's own targets (not for third-party headers, which come in as SYSTEM).
function(billetmark_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wshadow)
endfunction()
